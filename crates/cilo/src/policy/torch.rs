//! PyTorch state dicts (`policy.pth`): a zip holding `<prefix>/data.pkl` (a pickle of an
//! OrderedDict of tensors) and `<prefix>/data/<key>` storages. Read with the restricted
//! unpickler; tensors become f64.

use std::collections::BTreeMap;
use std::io::Cursor;

use super::error::PolicyError;
use super::pickle::{unpickle, Value};
use super::zipread;

/// A dense tensor in C order, converted to f64.
#[derive(Debug, Clone, PartialEq)]
pub struct Tensor {
    /// Dimensions.
    pub shape: Vec<usize>,
    /// Elements in C order.
    pub data: Vec<f64>,
}

/// The globals a state dict may name.
fn torch_allowed(module: &str, name: &str) -> bool {
    matches!(
        (module, name),
        ("collections", "OrderedDict")
            | ("torch._utils", "_rebuild_tensor_v2")
            | ("torch._utils", "_rebuild_parameter")
            | ("torch", "FloatStorage")
            | ("torch", "DoubleStorage")
            | ("torch", "LongStorage")
            | ("torch", "IntStorage")
    )
}

#[derive(Clone, Copy)]
enum StorageType {
    F32,
    F64,
    I64,
    I32,
}

impl StorageType {
    fn size(self) -> usize {
        match self {
            StorageType::F32 | StorageType::I32 => 4,
            StorageType::F64 | StorageType::I64 => 8,
        }
    }
}

struct Loader<'a> {
    file: &'a str,
    zip: zip::ZipArchive<Cursor<&'a [u8]>>,
    prefix: String,
    storages: BTreeMap<String, (StorageType, usize, Vec<u8>)>,
}

impl Loader<'_> {
    fn invalid(&self, reason: impl Into<String>) -> PolicyError {
        PolicyError::Invalid {
            file: self.file.to_string(),
            reason: reason.into(),
        }
    }

    /// Resolves a persistent id `('storage', torch.FloatStorage, key, location, numel)`.
    fn storage(&mut self, pid: &Value) -> Result<String, PolicyError> {
        let items = pid
            .items()
            .ok_or_else(|| self.invalid("persistent id is not a tuple"))?;
        let [tag, ty, key, _location, numel] = items.as_slice() else {
            return Err(self.invalid(format!(
                "persistent id has {} fields, expected 5",
                items.len()
            )));
        };
        if tag.as_str() != Some("storage") {
            return Err(self.invalid("persistent id is not a storage"));
        }
        let ty = match ty {
            Value::Global(g) => match g.name.as_str() {
                "FloatStorage" => StorageType::F32,
                "DoubleStorage" => StorageType::F64,
                "LongStorage" => StorageType::I64,
                "IntStorage" => StorageType::I32,
                other => return Err(self.invalid(format!("unsupported storage type {other}"))),
            },
            other => return Err(self.invalid(format!("storage type is a {}", other.kind()))),
        };
        let key = key
            .as_str()
            .ok_or_else(|| self.invalid("storage key is not a string"))?
            .to_string();
        let numel = numel
            .as_int()
            .and_then(|n| usize::try_from(n).ok())
            .ok_or_else(|| self.invalid("storage size is not a non-negative integer"))?;
        if self.storages.contains_key(&key) {
            return Ok(key);
        }
        let entry = format!("{}data/{key}", self.prefix);
        let needed = (numel as u64).saturating_mul(ty.size() as u64);
        let declared =
            self.zip
                .by_name(&entry)
                .map(|e| e.size())
                .map_err(|_| PolicyError::Missing {
                    file: self.file.to_string(),
                    what: format!("storage entry '{entry}'"),
                })?;
        if needed > declared {
            return Err(PolicyError::TooLarge {
                file: self.file.to_string(),
                what: format!("storage '{key}' ({numel} elements)"),
                needed,
                available: declared,
            });
        }
        let bytes =
            zipread::read_entry(&mut self.zip, &entry, self.file, zipread::MAX_ENTRY_BYTES)?;
        self.storages.insert(key.clone(), (ty, numel, bytes));
        Ok(key)
    }

    fn tensor(&mut self, name: &str, v: &Value) -> Result<Tensor, PolicyError> {
        let obj = match v {
            Value::Object(o) => o.clone(),
            other => {
                return Err(self.invalid(format!("'{name}' is a {}, not a tensor", other.kind())))
            }
        };
        let (class, args) = {
            let o = obj.borrow();
            (o.class.name.clone(), o.args.clone())
        };
        if class == "_rebuild_parameter" {
            let inner = args
                .first()
                .cloned()
                .ok_or_else(|| self.invalid(format!("'{name}': empty parameter")))?;
            return self.tensor(name, &inner);
        }
        if class != "_rebuild_tensor_v2" || args.len() < 4 {
            return Err(self.invalid(format!("'{name}' is not a rebuilt tensor")));
        }
        let pid = match &args[0] {
            Value::PersId(p) => p.as_ref().clone(),
            other => return Err(self.invalid(format!("'{name}': storage is a {}", other.kind()))),
        };
        let key = self.storage(&pid)?;
        let ints = |v: &Value, what: &str| -> Result<Vec<usize>, PolicyError> {
            v.items()
                .and_then(|xs| {
                    xs.iter()
                        .map(|x| x.as_int().and_then(|i| usize::try_from(i).ok()))
                        .collect::<Option<Vec<_>>>()
                })
                .ok_or_else(|| PolicyError::Invalid {
                    file: self.file.to_string(),
                    reason: format!("'{name}': {what} is not a tuple of non-negative integers"),
                })
        };
        let offset = args[1]
            .as_int()
            .and_then(|i| usize::try_from(i).ok())
            .ok_or_else(|| self.invalid(format!("'{name}': bad storage offset")))?;
        let shape = ints(&args[2], "size")?;
        let stride = ints(&args[3], "stride")?;
        if shape.len() != stride.len() {
            return Err(self.invalid(format!("'{name}': size and stride differ in length")));
        }
        let (ty, numel, bytes) = &self.storages[&key];
        let (ty, numel) = (*ty, *numel);
        let too_large = |needed: u64| PolicyError::TooLarge {
            file: self.file.to_string(),
            what: format!("tensor '{name}' of shape {shape:?}"),
            needed,
            available: (numel * ty.size()) as u64,
        };
        let count = shape
            .iter()
            .try_fold(1u64, |a, &d| a.checked_mul(d as u64))
            .ok_or_else(|| too_large(u64::MAX))?;
        if count > numel as u64 {
            return Err(too_large(count.saturating_mul(ty.size() as u64)));
        }
        let mut last = offset as u64;
        if count > 0 {
            for (&d, &s) in shape.iter().zip(&stride) {
                last = last.saturating_add((d as u64 - 1).saturating_mul(s as u64));
            }
            if last >= numel as u64 {
                return Err(too_large(
                    last.saturating_add(1).saturating_mul(ty.size() as u64),
                ));
            }
        }
        let read = |i: usize| -> f64 {
            let b = &bytes[i * ty.size()..(i + 1) * ty.size()];
            match ty {
                StorageType::F32 => f32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
                StorageType::I32 => i32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
                StorageType::F64 => f64::from_le_bytes(b.try_into().unwrap_or([0; 8])),
                StorageType::I64 => i64::from_le_bytes(b.try_into().unwrap_or([0; 8])) as f64,
            }
        };
        let mut data = Vec::with_capacity(count as usize);
        let mut idx = vec![0usize; shape.len()];
        for _ in 0..count {
            let pos = offset + idx.iter().zip(&stride).map(|(i, s)| i * s).sum::<usize>();
            data.push(read(pos));
            for k in (0..idx.len()).rev() {
                idx[k] += 1;
                if idx[k] < shape[k] {
                    break;
                }
                idx[k] = 0;
            }
        }
        Ok(Tensor { shape, data })
    }
}

/// Reads a PyTorch state dict from the bytes of a `.pth` zip; `file` names it in errors.
pub fn load_state_dict(bytes: &[u8], file: &str) -> Result<BTreeMap<String, Tensor>, PolicyError> {
    let mut zip = zipread::open(Cursor::new(bytes), file)?;
    let pkl = zipread::names(&zip)
        .into_iter()
        .find(|n| n == "data.pkl" || n.ends_with("/data.pkl"))
        .ok_or_else(|| PolicyError::Missing {
            file: file.to_string(),
            what: "data.pkl (is this a PyTorch zip file?)".to_string(),
        })?;
    let prefix = pkl.strip_suffix("data.pkl").unwrap_or("").to_string();
    let pickle = zipread::read_entry(&mut zip, &pkl, file, zipread::MAX_ENTRY_BYTES)?;
    let root = unpickle(&pickle, &format!("{file}[{pkl}]"), &torch_allowed, true)?;
    let mut loader = Loader {
        file,
        zip,
        prefix,
        storages: BTreeMap::new(),
    };
    let entries = match &root {
        Value::Dict(d) => d.borrow().clone(),
        other => {
            return Err(loader.invalid(format!(
                "the pickle holds a {}, expected a state dict",
                other.kind()
            )))
        }
    };
    let mut out = BTreeMap::new();
    for (k, v) in entries {
        let name = k
            .as_str()
            .ok_or_else(|| loader.invalid("a state dict key is not a string"))?
            .to_string();
        let t = loader.tensor(&name, &v)?;
        out.insert(name, t);
    }
    Ok(out)
}
