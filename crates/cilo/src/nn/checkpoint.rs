//! Checkpoints: safetensors files with PyTorch's parameter names and shapes, the architecture
//! (a [`NetConfig`] as JSON) in the header metadata under `cilo_arch` and in a `.json` file next
//! to it. `safetensors.torch.load_file(path)` opens them; `model.load_state_dict` of the
//! authors' `MlpWithAttention` / `MLP` accepts them.
//!
//! Reading and writing stream tensor by tensor (D's first layer alone is 180 MB): the header is
//! parsed with serde_json, the layout is the one of the safetensors specification (8-byte
//! little-endian header length, JSON header, then the data). Writes go to a temporary file in
//! the same directory, are synced and then renamed over the target.

use super::adam::Adam;
use super::config::NetConfig;
use super::error::{io_err, NnError, Result};
use super::float::Float;
use super::network::Network;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Read, Write};
use std::path::{Path, PathBuf};

/// Metadata key holding the architecture JSON.
pub const ARCH_KEY: &str = "cilo_arch";

fn sidecar(path: &Path) -> PathBuf {
    path.with_extension("json")
}

/// Writes `bytes_fn`'s output to `path` atomically (temp file + fsync + rename).
fn atomic_write(
    path: &Path,
    write: impl FnOnce(&mut BufWriter<File>) -> std::io::Result<()>,
) -> Result<()> {
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = dir.join(format!(".{name}.tmp-{}", std::process::id()));
    let result = (|| {
        let f = File::create(&tmp)?;
        let mut w = BufWriter::with_capacity(1 << 20, f);
        write(&mut w)?;
        let f = w.into_inner().map_err(|e| e.into_error())?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if let Err(e) = result {
        let _ = std::fs::remove_file(&tmp);
        return Err(io_err(path, e));
    }
    Ok(())
}

/// Writes a safetensors file with the given tensors (streamed by `fill`) and metadata.
fn write_tensors<T: Float>(
    path: &Path,
    meta: &[(&str, String)],
    tensors: &[(String, Vec<usize>)],
    mut fill: impl FnMut(usize, usize, &mut [T]) -> std::io::Result<()>,
) -> Result<()> {
    let sz = std::mem::size_of::<T>();
    let mut header = serde_json::Map::new();
    let mut m = serde_json::Map::new();
    m.insert("format".into(), "pt".into());
    for (k, v) in meta {
        m.insert((*k).into(), v.clone().into());
    }
    header.insert("__metadata__".into(), m.into());
    let mut offset = 0usize;
    for (name, shape) in tensors {
        let n = shape.iter().product::<usize>() * sz;
        header.insert(
            name.clone(),
            serde_json::json!({"dtype": T::DTYPE, "shape": shape, "data_offsets": [offset, offset + n]}),
        );
        offset += n;
    }
    let mut hbytes = serde_json::to_vec(&header).map_err(|e| NnError::Checkpoint(e.to_string()))?;
    while !hbytes.len().is_multiple_of(8) {
        hbytes.push(b' ');
    }
    atomic_write(path, |w| {
        w.write_all(&(hbytes.len() as u64).to_le_bytes())?;
        w.write_all(&hbytes)?;
        let mut buf: Vec<T> = std::iter::repeat_n(T::ZERO, 1 << 16).collect();
        for (ti, (_, shape)) in tensors.iter().enumerate() {
            let n: usize = shape.iter().product();
            let mut done = 0;
            while done < n {
                let k = (n - done).min(buf.len());
                fill(ti, done, &mut buf[..k])?;
                w.write_all(&T::to_le_bytes_vec(&buf[..k]))?;
                done += k;
            }
        }
        Ok(())
    })
}

/// Saves Adam's state (step count, configuration and both moments of every parameter that has
/// them, as tensors `<index>.exp_avg` / `<index>.exp_avg_sq` in parameter order, PyTorch's
/// optimizer-state naming) so that training resumes exactly.
pub fn save_optimizer<T: Float>(opt: &Adam<T>, path: &Path) -> Result<()> {
    let lens = opt.state_lens();
    let mut tensors = Vec::new();
    for &(i, n) in &lens {
        tensors.push((format!("{i}.exp_avg"), vec![n]));
        tensors.push((format!("{i}.exp_avg_sq"), vec![n]));
    }
    let cfg =
        serde_json::to_string(opt.config()).map_err(|e| NnError::Checkpoint(e.to_string()))?;
    let meta = [("step", opt.steps().to_string()), ("adam", cfg)];
    write_tensors::<T>(path, &meta, &tensors, |ti, off, out| {
        opt.read_moment(lens[ti / 2].0, ti % 2, off, out)
    })
}

/// Restores Adam's state written by [`save_optimizer`]. The step count and moments are
/// replaced; the learning rate and storage stay those of `opt`.
pub fn load_optimizer<T: Float>(opt: &mut Adam<T>, path: &Path) -> Result<()> {
    use std::os::unix::fs::FileExt;
    let mut f = File::open(path).map_err(|e| io_err(path, e))?;
    let h = read_header(path, &mut f)?;
    let step: u64 = h
        .metadata
        .get("step")
        .and_then(|s| s.parse().ok())
        .ok_or_else(|| bad(path, "no `step` metadata (not an optimiser checkpoint)"))?;
    let mut todo = Vec::new();
    for (name, e) in &h.entries {
        let (idx, which) = match name.split_once('.') {
            Some((i, "exp_avg")) => (i, 0),
            Some((i, "exp_avg_sq")) => (i, 1),
            _ => return Err(bad(path, format!("unexpected tensor {name}"))),
        };
        let idx: usize = idx
            .parse()
            .map_err(|_| bad(path, format!("unexpected tensor {name}")))?;
        if e.dtype != T::DTYPE
            || e.shape.len() != 1
            || e.end - e.start != e.shape[0] * std::mem::size_of::<T>()
        {
            return Err(bad(
                path,
                format!("{name}: dtype {} shape {:?} does not fit", e.dtype, e.shape),
            ));
        }
        todo.push((idx, which, e));
    }
    todo.sort_by_key(|t| (t.0, t.1));
    for &(idx, which, e) in &todo {
        let n = e.shape[0];
        if which == 0 {
            opt.reset_state(idx, n)?;
        }
        let sz = std::mem::size_of::<T>();
        let mut bytes = vec![0u8; (1 << 16) * sz];
        let mut done = 0;
        while done < n {
            let k = (n - done).min(1 << 16);
            let b = &mut bytes[..k * sz];
            f.read_exact_at(b, h.data_start + (e.start + done * sz) as u64)
                .map_err(|err| io_err(path, err))?;
            let vals = T::from_le_bytes_vec(b).unwrap_or_default();
            opt.write_moment(idx, which, done, &vals)
                .map_err(|err| io_err(path, err))?;
            done += k;
        }
    }
    opt.set_steps(step);
    Ok(())
}

/// Saves the parameters and the architecture of `net` to `path` (and `path` with extension
/// `.json`).
pub fn save<T: Float>(net: &Network<T>, path: &Path) -> Result<()> {
    let arch =
        serde_json::to_string(net.config()).map_err(|e| NnError::Checkpoint(e.to_string()))?;
    let tensors: Vec<(String, Vec<usize>)> = net
        .params()
        .iter()
        .map(|p| (p.name.clone(), p.shape.clone()))
        .collect();
    let params = net.params();
    write_tensors::<T>(path, &[(ARCH_KEY, arch)], &tensors, |ti, off, out| {
        params[ti].read_values(off, out)
    })?;
    let pretty = serde_json::to_string_pretty(net.config())
        .map_err(|e| NnError::Checkpoint(e.to_string()))?;
    atomic_write(&sidecar(path), |w| w.write_all(pretty.as_bytes()))
}

struct Entry {
    dtype: String,
    shape: Vec<usize>,
    start: usize,
    end: usize,
}

struct Header {
    entries: BTreeMap<String, Entry>,
    metadata: BTreeMap<String, String>,
    data_start: u64,
}

fn bad(path: &Path, what: impl std::fmt::Display) -> NnError {
    NnError::Checkpoint(format!("{}: {what}", path.display()))
}

fn read_header(path: &Path, f: &mut File) -> Result<Header> {
    let mut len = [0u8; 8];
    f.read_exact(&mut len).map_err(|e| io_err(path, e))?;
    let n = u64::from_le_bytes(len);
    if n > 100_000_000 {
        return Err(bad(path, "not a safetensors file (header too large)"));
    }
    let mut h = vec![0u8; n as usize];
    f.read_exact(&mut h).map_err(|e| io_err(path, e))?;
    let v: serde_json::Value =
        serde_json::from_slice(&h).map_err(|e| bad(path, format!("bad header: {e}")))?;
    let obj = v
        .as_object()
        .ok_or_else(|| bad(path, "header is not an object"))?;
    let mut entries = BTreeMap::new();
    let mut metadata = BTreeMap::new();
    for (k, e) in obj {
        if k == "__metadata__" {
            if let Some(m) = e.as_object() {
                for (mk, mv) in m {
                    metadata.insert(mk.clone(), mv.as_str().unwrap_or_default().to_string());
                }
            }
            continue;
        }
        let dtype = e["dtype"].as_str().unwrap_or_default().to_string();
        let shape: Vec<usize> = e["shape"]
            .as_array()
            .map(|a| {
                a.iter()
                    .filter_map(|x| x.as_u64().map(|x| x as usize))
                    .collect()
            })
            .ok_or_else(|| bad(path, format!("tensor {k} has no shape")))?;
        let off = e["data_offsets"]
            .as_array()
            .ok_or_else(|| bad(path, format!("tensor {k} has no offsets")))?;
        let (start, end) = match (
            off.first().and_then(|x| x.as_u64()),
            off.get(1).and_then(|x| x.as_u64()),
        ) {
            (Some(a), Some(b)) if a <= b => (a as usize, b as usize),
            _ => return Err(bad(path, format!("tensor {k} has bad offsets"))),
        };
        entries.insert(
            k.clone(),
            Entry {
                dtype,
                shape,
                start,
                end,
            },
        );
    }
    Ok(Header {
        entries,
        metadata,
        data_start: 8 + n,
    })
}

/// Reads the architecture stored in a checkpoint.
pub fn read_config(path: &Path) -> Result<NetConfig> {
    let mut f = File::open(path).map_err(|e| io_err(path, e))?;
    let h = read_header(path, &mut f)?;
    let arch = h
        .metadata
        .get(ARCH_KEY)
        .ok_or_else(|| bad(path, format!("no `{ARCH_KEY}` metadata")))?;
    serde_json::from_str(arch).map_err(|e| bad(path, format!("bad architecture JSON: {e}")))
}

/// Builds the network described by a checkpoint and loads its parameters.
pub fn load<T: Float>(path: &Path) -> Result<Network<T>> {
    let mut net = Network::new(read_config(path)?)?;
    load_into(&mut net, path)?;
    Ok(net)
}

/// Loads parameters into an existing network. Every name, shape and dtype must match; the
/// error lists every difference (missing, unexpected, wrong shape).
pub fn load_into<T: Float>(net: &mut Network<T>, path: &Path) -> Result<()> {
    use std::os::unix::fs::FileExt;
    let mut f = File::open(path).map_err(|e| io_err(path, e))?;
    let h = read_header(path, &mut f)?;
    let mut problems = Vec::new();
    for p in net.params() {
        match h.entries.get(&p.name) {
            None => problems.push(format!("missing {} {:?}", p.name, p.shape)),
            Some(e) => {
                if e.shape != p.shape {
                    problems.push(format!(
                        "{}: shape {:?} in file, {:?} expected",
                        p.name, e.shape, p.shape
                    ));
                } else if e.dtype != "F32" && e.dtype != "F64" {
                    problems.push(format!(
                        "{}: dtype {} not supported (F32 or F64)",
                        p.name, e.dtype
                    ));
                } else {
                    let esz = if e.dtype == "F32" { 4 } else { 8 };
                    if e.end - e.start != p.len() * esz {
                        problems.push(format!(
                            "{}: {} bytes for {} elements",
                            p.name,
                            e.end - e.start,
                            p.len()
                        ));
                    }
                }
            }
        }
    }
    for name in h.entries.keys() {
        if !net.params().iter().any(|p| &p.name == name) {
            problems.push(format!("unexpected {name}"));
        }
    }
    if !problems.is_empty() {
        return Err(bad(path, problems.join("; ")));
    }
    for p in net.params_mut() {
        let e = &h.entries[&p.name];
        let is32 = e.dtype == "F32";
        let esz = if is32 { 4 } else { 8 };
        let mut buf = vec![0u8; (1 << 16) * esz];
        let mut done = 0usize;
        while done < p.len() {
            let k = (p.len() - done).min(1 << 16);
            let b = &mut buf[..k * esz];
            f.read_exact_at(b, h.data_start + (e.start + done * esz) as u64)
                .map_err(|err| io_err(path, err))?;
            let vals: Vec<T> = if is32 {
                f32::from_le_bytes_vec(b)
                    .unwrap_or_default()
                    .into_iter()
                    .map(|x| T::from_f64(x as f64))
                    .collect()
            } else {
                f64::from_le_bytes_vec(b)
                    .unwrap_or_default()
                    .into_iter()
                    .map(T::from_f64)
                    .collect()
            };
            p.write_values(done, &vals)
                .map_err(|err| io_err(path, err))?;
            done += k;
        }
    }
    Ok(())
}
