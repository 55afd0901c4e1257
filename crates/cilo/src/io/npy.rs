//! The .npy format: header parsing and writing, and element (de)serialisation.
//!
//! Format: magic `\x93NUMPY`, version (major, minor), header length (u16 for 1.0, u32 for 2.0/3.0),
//! then a Python dict literal `{'descr': '<f8', 'fortran_order': False, 'shape': (3, 4), }` padded
//! with spaces and a newline, then the raw little-endian elements in C order.

use std::io::Read;

use super::array::{ArrayData, ArrayRef, Dtype, NpyArray, NpyView};
use super::error::IoError;

const MAGIC: &[u8; 6] = b"\x93NUMPY";
/// Headers longer than this are refused (numpy writes well under 1 KiB).
const MAX_HEADER_LEN: usize = 1 << 20;
/// Bytes read at a time, so a lying size cannot make us allocate before data arrives.
const CHUNK: usize = 1 << 24;

/// A parsed .npy header.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Header {
    pub dtype: Dtype,
    pub shape: Vec<usize>,
}

impl Header {
    /// Data bytes the header declares, or an overflow error.
    pub fn data_bytes(&self, file: &str) -> Result<u64, IoError> {
        let overflow = || IoError::ShapeOverflow {
            file: file.to_string(),
            shape: self.shape.clone(),
        };
        let mut n: u64 = self.dtype.size() as u64;
        for &d in &self.shape {
            n = n.checked_mul(d as u64).ok_or_else(overflow)?;
        }
        // The element count must fit in usize too.
        usize::try_from(n).map_err(|_| overflow())?;
        Ok(n)
    }
}

/// Reads exactly `buf.len()` bytes, or reports how many were there.
fn read_full<R: Read>(r: &mut R, buf: &mut [u8], file: &str) -> Result<usize, IoError> {
    let mut got = 0;
    while got < buf.len() {
        match r.read(&mut buf[got..]) {
            Ok(0) => break,
            Ok(k) => got += k,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => {
                return Err(IoError::Os {
                    file: file.to_string(),
                    action: "reading",
                    source: e,
                })
            }
        }
    }
    Ok(got)
}

/// Reads the magic, version and header; returns the header and the number of bytes consumed.
pub(crate) fn read_header<R: Read>(r: &mut R, file: &str) -> Result<(Header, u64), IoError> {
    let mut pre = [0u8; 8];
    let got = read_full(r, &mut pre, file)?;
    if got < 6 || &pre[..6] != MAGIC {
        return Err(IoError::BadMagic {
            file: file.to_string(),
        });
    }
    if got < 8 {
        return Err(bad_header(file, "file ends inside the version bytes"));
    }
    let (major, minor) = (pre[6], pre[7]);
    let len_bytes = match (major, minor) {
        (1, 0) => 2,
        (2, 0) | (3, 0) => 4,
        _ => {
            return Err(IoError::UnsupportedVersion {
                file: file.to_string(),
                major,
                minor,
            })
        }
    };
    let mut lb = [0u8; 4];
    if read_full(r, &mut lb[..len_bytes], file)? < len_bytes {
        return Err(bad_header(file, "file ends inside the header length"));
    }
    let hlen = u32::from_le_bytes(lb) as usize;
    if hlen > MAX_HEADER_LEN {
        return Err(bad_header(
            file,
            &format!("header length {hlen} exceeds the limit of {MAX_HEADER_LEN} bytes"),
        ));
    }
    let mut text = vec![0u8; hlen];
    let got = read_full(r, &mut text, file)?;
    if got < hlen {
        return Err(bad_header(
            file,
            &format!("file ends inside the header (expected {hlen} bytes, got {got})"),
        ));
    }
    let text = if major == 3 {
        String::from_utf8(text).map_err(|_| bad_header(file, "header is not UTF-8"))?
    } else {
        if !text.is_ascii() {
            return Err(bad_header(file, "header is not ASCII"));
        }
        String::from_utf8(text).map_err(|_| bad_header(file, "header is not ASCII"))?
    };
    let header = parse_header(&text, file)?;
    Ok((header, (6 + 2 + len_bytes + hlen) as u64))
}

fn bad_header(file: &str, reason: &str) -> IoError {
    IoError::BadHeader {
        file: file.to_string(),
        reason: reason.to_string(),
    }
}

/// A value of the tiny Python literal language used by .npy headers.
#[derive(Debug, Clone, PartialEq)]
enum Lit {
    Str(String),
    Bool(bool),
    Int(u64),
    Tuple(Vec<Lit>),
    /// Lists and dicts appear in structured dtypes; we only need to recognise them.
    Other(&'static str),
}

struct Parser<'a> {
    s: &'a [u8],
    i: usize,
}

impl Parser<'_> {
    fn ws(&mut self) {
        while self.i < self.s.len() && (self.s[self.i] as char).is_ascii_whitespace() {
            self.i += 1;
        }
    }
    fn peek(&mut self) -> Option<u8> {
        self.ws();
        self.s.get(self.i).copied()
    }
    fn eat(&mut self, c: u8) -> bool {
        if self.peek() == Some(c) {
            self.i += 1;
            true
        } else {
            false
        }
    }
    fn value(&mut self, depth: usize) -> Result<Lit, String> {
        if depth > 16 {
            return Err("nesting too deep".into());
        }
        match self.peek() {
            Some(q @ (b'\'' | b'"')) => {
                self.i += 1;
                let start = self.i;
                while self.i < self.s.len() && self.s[self.i] != q {
                    if self.s[self.i] == b'\\' {
                        return Err("escapes in strings are not supported".into());
                    }
                    self.i += 1;
                }
                if self.i >= self.s.len() {
                    return Err("unterminated string".into());
                }
                let v = String::from_utf8_lossy(&self.s[start..self.i]).into_owned();
                self.i += 1;
                Ok(Lit::Str(v))
            }
            Some(b'(') | Some(b'[') => {
                let open = self.s[self.i];
                let close = if open == b'(' { b')' } else { b']' };
                self.i += 1;
                let mut items = Vec::new();
                loop {
                    if self.eat(close) {
                        break;
                    }
                    items.push(self.value(depth + 1)?);
                    if self.eat(close) {
                        break;
                    }
                    if !self.eat(b',') {
                        return Err("expected ',' in a sequence".into());
                    }
                }
                Ok(if open == b'(' {
                    Lit::Tuple(items)
                } else {
                    Lit::Other("list")
                })
            }
            Some(b'{') => {
                self.dict(depth + 1)?;
                Ok(Lit::Other("dict"))
            }
            Some(c) if c.is_ascii_digit() => {
                let start = self.i;
                while self.i < self.s.len() && self.s[self.i].is_ascii_digit() {
                    self.i += 1;
                }
                // Python 2 era headers may write 3L.
                let digits = std::str::from_utf8(&self.s[start..self.i]).unwrap_or("");
                if self.i < self.s.len() && self.s[self.i] == b'L' {
                    self.i += 1;
                }
                digits
                    .parse::<u64>()
                    .map(Lit::Int)
                    .map_err(|_| format!("integer {digits} is too large"))
            }
            Some(_) => {
                for (word, lit) in [("True", Lit::Bool(true)), ("False", Lit::Bool(false))] {
                    if self.s[self.i..].starts_with(word.as_bytes()) {
                        self.i += word.len();
                        return Ok(lit);
                    }
                }
                Err(format!("unexpected character at offset {}", self.i))
            }
            None => Err("unexpected end of header".into()),
        }
    }
    fn dict(&mut self, depth: usize) -> Result<Vec<(String, Lit)>, String> {
        if !self.eat(b'{') {
            return Err("expected '{'".into());
        }
        let mut out = Vec::new();
        loop {
            if self.eat(b'}') {
                break;
            }
            let key = match self.value(depth)? {
                Lit::Str(k) => k,
                _ => return Err("dictionary keys must be strings".into()),
            };
            if !self.eat(b':') {
                return Err(format!("expected ':' after key '{key}'"));
            }
            let v = self.value(depth)?;
            out.push((key, v));
            if self.eat(b'}') {
                break;
            }
            if !self.eat(b',') {
                return Err("expected ',' between dictionary items".into());
            }
        }
        Ok(out)
    }
}

/// Parses the header dictionary and checks dtype, order and shape.
pub(crate) fn parse_header(text: &str, file: &str) -> Result<Header, IoError> {
    let mut p = Parser {
        s: text.as_bytes(),
        i: 0,
    };
    let items = p.dict(0).map_err(|r| bad_header(file, &r))?;
    if p.peek().is_some() {
        return Err(bad_header(file, "text after the header dictionary"));
    }
    let get = |k: &str| items.iter().find(|(key, _)| key == k).map(|(_, v)| v);
    let descr = match get("descr") {
        Some(Lit::Str(d)) => d.clone(),
        Some(Lit::Other(kind)) => {
            return Err(IoError::UnsupportedDtype {
                file: file.to_string(),
                descr: format!("structured dtype ({kind})"),
            })
        }
        Some(_) => return Err(bad_header(file, "'descr' is not a string")),
        None => return Err(bad_header(file, "missing key 'descr'")),
    };
    match get("fortran_order") {
        Some(Lit::Bool(false)) => {}
        Some(Lit::Bool(true)) => {
            return Err(IoError::FortranOrder {
                file: file.to_string(),
            })
        }
        Some(_) => return Err(bad_header(file, "'fortran_order' is not True or False")),
        None => return Err(bad_header(file, "missing key 'fortran_order'")),
    }
    let shape = match get("shape") {
        Some(Lit::Tuple(items)) => items
            .iter()
            .map(|d| match d {
                Lit::Int(n) => usize::try_from(*n).map_err(|_| {
                    bad_header(file, &format!("dimension {n} does not fit in memory"))
                }),
                _ => Err(bad_header(
                    file,
                    "'shape' must be a tuple of non-negative integers",
                )),
            })
            .collect::<Result<Vec<_>, _>>()?,
        Some(_) => return Err(bad_header(file, "'shape' is not a tuple")),
        None => return Err(bad_header(file, "missing key 'shape'")),
    };
    let dtype = parse_descr(&descr, file)?;
    Ok(Header { dtype, shape })
}

fn parse_descr(descr: &str, file: &str) -> Result<Dtype, IoError> {
    let unsupported = || IoError::UnsupportedDtype {
        file: file.to_string(),
        descr: descr.to_string(),
    };
    let mut chars = descr.chars();
    let (order, rest) = match chars.next() {
        Some(c @ ('<' | '>' | '|' | '=')) => (c, chars.as_str()),
        _ => ('=', descr),
    };
    if rest.starts_with('O') {
        return Err(IoError::ObjectArray {
            file: file.to_string(),
            descr: descr.to_string(),
        });
    }
    let dtype = match rest {
        "f4" => Dtype::F32,
        "f8" => Dtype::F64,
        "b1" | "?" => Dtype::Bool,
        "i8" => Dtype::I64,
        "i4" => Dtype::I32,
        "u1" => Dtype::U8,
        _ => return Err(unsupported()),
    };
    if order == '>' && dtype.size() > 1 {
        return Err(IoError::BigEndian {
            file: file.to_string(),
            descr: descr.to_string(),
        });
    }
    Ok(dtype)
}

/// Reads the array data that follows a header. `available` is an upper bound on the bytes the
/// source can hold (checked before allocating); the source must end right after the data.
pub(crate) fn read_data<R: Read>(
    r: &mut R,
    header: &Header,
    available: u64,
    file: &str,
) -> Result<NpyArray, IoError> {
    let needed = header.data_bytes(file)?;
    if needed > available {
        return Err(IoError::TooLarge {
            file: file.to_string(),
            shape: header.shape.clone(),
            needed,
            available,
        });
    }
    let needed_usize = needed as usize; // checked in data_bytes
    let mut bytes = Vec::with_capacity(needed_usize.min(CHUNK));
    while bytes.len() < needed_usize {
        let start = bytes.len();
        let step = (needed_usize - start).min(CHUNK);
        bytes.resize(start + step, 0);
        let got = read_full(r, &mut bytes[start..], file)?;
        if got < step {
            return Err(IoError::Truncated {
                file: file.to_string(),
                expected: needed,
                got: (start + got) as u64,
            });
        }
    }
    let mut probe = [0u8; 4096];
    let mut extra = 0u64;
    loop {
        let k = read_full(r, &mut probe, file)?;
        extra += k as u64;
        if k < probe.len() {
            break;
        }
    }
    if extra > 0 {
        return Err(IoError::TrailingData {
            file: file.to_string(),
            extra,
        });
    }
    let data = decode(header.dtype, &bytes, file)?;
    Ok(NpyArray {
        shape: header.shape.clone(),
        data,
    })
}

fn decode(dtype: Dtype, b: &[u8], file: &str) -> Result<ArrayData, IoError> {
    fn le<const N: usize, T>(b: &[u8], f: fn([u8; N]) -> T) -> Vec<T> {
        b.chunks_exact(N)
            .map(|c| {
                let mut a = [0u8; N];
                a.copy_from_slice(c);
                f(a)
            })
            .collect()
    }
    Ok(match dtype {
        Dtype::F32 => ArrayData::F32(le(b, f32::from_le_bytes)),
        Dtype::F64 => ArrayData::F64(le(b, f64::from_le_bytes)),
        Dtype::I32 => ArrayData::I32(le(b, i32::from_le_bytes)),
        Dtype::I64 => ArrayData::I64(le(b, i64::from_le_bytes)),
        Dtype::U8 => ArrayData::U8(b.to_vec()),
        Dtype::Bool => ArrayData::Bool(
            b.iter()
                .enumerate()
                .map(|(index, &v)| match v {
                    0 => Ok(false),
                    1 => Ok(true),
                    _ => Err(IoError::BadBool {
                        file: file.to_string(),
                        index,
                        value: v,
                    }),
                })
                .collect::<Result<_, _>>()?,
        ),
    })
}

/// The whole .npy file of `a`, in memory.
pub(crate) fn encode(a: &NpyArray, file: &str) -> Result<Vec<u8>, IoError> {
    let v = a.view();
    let mut out = header(&v, file)?;
    out.reserve(v.data.len() * v.data.dtype().size());
    write_data(v.data, &mut out).map_err(|e| IoError::Os {
        file: file.to_string(),
        action: "encoding",
        source: e,
    })?;
    Ok(out)
}

/// The .npy header of `v` (magic, version, the padded dict), after checking that the shape
/// matches the data.
pub(crate) fn header(v: &NpyView<'_>, file: &str) -> Result<Vec<u8>, IoError> {
    let expected = v
        .shape
        .iter()
        .try_fold(1usize, |acc, &d| acc.checked_mul(d))
        .ok_or_else(|| IoError::ShapeOverflow {
            file: file.to_string(),
            shape: v.shape.clone(),
        })?;
    if expected != v.data.len() {
        return Err(IoError::ShapeMismatch {
            file: file.to_string(),
            shape: v.shape.clone(),
            expected,
            got: v.data.len(),
        });
    }
    let shape = match v.shape.as_slice() {
        [] => "()".to_string(),
        [n] => format!("({n},)"),
        dims => format!(
            "({})",
            dims.iter()
                .map(|d| d.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ),
    };
    let mut dict = format!(
        "{{'descr': '{}', 'fortran_order': False, 'shape': {}, }}",
        v.data.dtype().descr(),
        shape
    );
    let (version, len_bytes) = if dict.len() + 12 < 65_000 {
        (1u8, 2)
    } else {
        (2u8, 4)
    };
    let unpadded = 6 + 2 + len_bytes + dict.len() + 1;
    let pad = (64 - unpadded % 64) % 64;
    dict.extend(std::iter::repeat_n(' ', pad));
    dict.push('\n');
    let mut out = Vec::with_capacity(6 + 2 + len_bytes + dict.len());
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&[version, 0]);
    if len_bytes == 2 {
        out.extend_from_slice(&(dict.len() as u16).to_le_bytes());
    } else {
        out.extend_from_slice(&(dict.len() as u32).to_le_bytes());
    }
    out.extend_from_slice(dict.as_bytes());
    Ok(out)
}

/// Writes the elements little-endian, through a small buffer (no copy of the whole array).
pub(crate) fn write_data(data: ArrayRef<'_>, w: &mut impl std::io::Write) -> std::io::Result<()> {
    const CHUNK: usize = 1 << 14;
    fn each<T: Copy, const N: usize>(
        v: &[T],
        w: &mut impl std::io::Write,
        bytes: impl Fn(T) -> [u8; N],
    ) -> std::io::Result<()> {
        let mut buf = Vec::with_capacity(CHUNK * N);
        for chunk in v.chunks(CHUNK) {
            buf.clear();
            for &x in chunk {
                buf.extend_from_slice(&bytes(x));
            }
            w.write_all(&buf)?;
        }
        Ok(())
    }
    match data {
        ArrayRef::F32(v) => each(v, w, f32::to_le_bytes),
        ArrayRef::F64(v) => each(v, w, f64::to_le_bytes),
        ArrayRef::I32(v) => each(v, w, i32::to_le_bytes),
        ArrayRef::I64(v) => each(v, w, i64::to_le_bytes),
        ArrayRef::U8(v) => w.write_all(v),
        ArrayRef::Bool(v) => each(v, w, |b| [u8::from(b)]),
    }
}
