//! A restricted unpickler: it understands the opcodes that PyTorch state dicts and SB3's
//! `vecnormalize.pkl` use, and resolves only an explicit list of globals. Nothing is ever
//! called: an allowed global becomes an inert [`Value::Global`], and "calling" it (REDUCE,
//! NEWOBJ) only records the class and arguments in a [`Value::Object`] that the caller interprets.
//! Any other global (e.g. `os.system`, `builtins.eval`, `subprocess.Popen`) is refused.

use std::cell::RefCell;
use std::rc::Rc;

use super::error::PolicyError;

/// Most stack entries or memo slots a pickle may create (ours use a few thousand).
const MAX_ITEMS: usize = 1 << 20;
/// Most operations that put values inside other values (tuples, calls, appends, BUILD). This
/// bounds the nesting depth, so dropping a hostile deeply nested value cannot overflow the stack;
/// a state dict needs about ten per tensor, a VecNormalize file a few hundred.
const MAX_NESTING_OPS: usize = 20_000;

/// A global (`module.name`) that a pickle may reference.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Global {
    /// Module, e.g. `collections`.
    pub module: String,
    /// Name, e.g. `OrderedDict`.
    pub name: String,
}

impl Global {
    /// `module.name`.
    pub fn full(&self) -> String {
        format!("{}.{}", self.module, self.name)
    }
}

/// A recorded call of an allowed global: `class(*args)` with state set by BUILD.
#[derive(Debug)]
pub struct Object {
    /// The callable.
    pub class: Global,
    /// Its positional arguments.
    pub args: Vec<Value>,
    /// The state given by BUILD (`__setstate__` / `__dict__`), if any.
    pub state: Option<Value>,
}

/// A decoded pickle value. Mutable containers are shared, as in Python, so that memo
/// references see later SETITEMS / APPENDS / BUILD.
#[derive(Debug, Clone)]
pub enum Value {
    /// `None`.
    None,
    /// `True` / `False`.
    Bool(bool),
    /// An integer that fits in i64.
    Int(i64),
    /// A float.
    Float(f64),
    /// A str.
    Str(String),
    /// bytes.
    Bytes(Rc<Vec<u8>>),
    /// A tuple.
    Tuple(Rc<Vec<Value>>),
    /// A list.
    List(Rc<RefCell<Vec<Value>>>),
    /// A dict (also `collections.OrderedDict`), in insertion order.
    Dict(Rc<RefCell<Vec<(Value, Value)>>>),
    /// An allowed global, not called.
    Global(Rc<Global>),
    /// A recorded call of an allowed global.
    Object(Rc<RefCell<Object>>),
    /// A persistent id (torch storages), resolved by the caller.
    PersId(Rc<Value>),
}

impl Value {
    /// The string, if this is a str.
    pub fn as_str(&self) -> Option<&str> {
        match self {
            Value::Str(s) => Some(s),
            _ => None,
        }
    }

    /// The integer, if this is an int.
    pub fn as_int(&self) -> Option<i64> {
        match self {
            Value::Int(i) => Some(*i),
            _ => None,
        }
    }

    /// The number as f64, if this is an int or float.
    pub fn as_f64(&self) -> Option<f64> {
        match self {
            Value::Int(i) => Some(*i as f64),
            Value::Float(f) => Some(*f),
            _ => None,
        }
    }

    /// The elements, if this is a tuple or list.
    pub fn items(&self) -> Option<Vec<Value>> {
        match self {
            Value::Tuple(t) => Some(t.as_ref().clone()),
            Value::List(l) => Some(l.borrow().clone()),
            _ => None,
        }
    }

    /// Looks up a string key, if this is a dict.
    pub fn get(&self, key: &str) -> Option<Value> {
        match self {
            Value::Dict(d) => d
                .borrow()
                .iter()
                .find(|(k, _)| k.as_str() == Some(key))
                .map(|(_, v)| v.clone()),
            _ => None,
        }
    }

    /// A short description for error messages.
    pub fn kind(&self) -> String {
        match self {
            Value::None => "None".into(),
            Value::Bool(_) => "bool".into(),
            Value::Int(_) => "int".into(),
            Value::Float(_) => "float".into(),
            Value::Str(_) => "str".into(),
            Value::Bytes(_) => "bytes".into(),
            Value::Tuple(_) => "tuple".into(),
            Value::List(_) => "list".into(),
            Value::Dict(_) => "dict".into(),
            Value::Global(g) => format!("global {}", g.full()),
            Value::Object(o) => format!("{} object", o.borrow().class.full()),
            Value::PersId(_) => "persistent id".into(),
        }
    }
}

/// Which globals a pickle may name.
pub trait Allow {
    /// True when `module.name` may be referenced.
    fn allows(&self, module: &str, name: &str) -> bool;
}

impl<F: Fn(&str, &str) -> bool> Allow for F {
    fn allows(&self, module: &str, name: &str) -> bool {
        self(module, name)
    }
}

struct Machine<'a> {
    data: &'a [u8],
    pos: usize,
    file: &'a str,
    stack: Vec<Value>,
    marks: Vec<usize>,
    memo: std::collections::HashMap<u32, Value>,
    allow_persid: bool,
    nesting_ops: usize,
}

impl Machine<'_> {
    fn err(&self, reason: impl Into<String>) -> PolicyError {
        PolicyError::Pickle {
            file: self.file.to_string(),
            offset: self.pos,
            reason: reason.into(),
        }
    }

    fn take(&mut self, n: usize) -> Result<&[u8], PolicyError> {
        if self.data.len() - self.pos < n {
            return Err(self.err(format!(
                "truncated: needs {n} more bytes, {} left",
                self.data.len() - self.pos
            )));
        }
        let s = &self.data[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }

    fn u8(&mut self) -> Result<u8, PolicyError> {
        Ok(self.take(1)?[0])
    }

    fn le<const N: usize>(&mut self) -> Result<[u8; N], PolicyError> {
        let mut a = [0u8; N];
        a.copy_from_slice(self.take(N)?);
        Ok(a)
    }

    fn len_u64(&mut self, n: u64) -> Result<usize, PolicyError> {
        let left = (self.data.len() - self.pos) as u64;
        if n > left {
            return Err(self.err(format!("declares {n} bytes but only {left} remain")));
        }
        Ok(n as usize)
    }

    fn line(&mut self) -> Result<String, PolicyError> {
        let rest = &self.data[self.pos..];
        let end = rest
            .iter()
            .position(|&b| b == b'\n')
            .ok_or_else(|| self.err("unterminated line"))?;
        let s =
            String::from_utf8(rest[..end].to_vec()).map_err(|_| self.err("line is not UTF-8"))?;
        self.pos += end + 1;
        Ok(s)
    }

    fn utf8(&mut self, n: usize) -> Result<Value, PolicyError> {
        let b = self.take(n)?.to_vec();
        String::from_utf8(b)
            .map(Value::Str)
            .map_err(|_| self.err("string is not UTF-8"))
    }

    fn push(&mut self, v: Value) -> Result<(), PolicyError> {
        if self.stack.len() >= MAX_ITEMS {
            return Err(self.err("stack too deep"));
        }
        self.stack.push(v);
        Ok(())
    }

    fn pop(&mut self) -> Result<Value, PolicyError> {
        let floor = self.marks.last().copied().unwrap_or(0);
        if self.stack.len() <= floor {
            return Err(self.err("stack underflow"));
        }
        Ok(self.stack.pop().expect("checked above"))
    }

    fn top(&mut self) -> Result<&Value, PolicyError> {
        if self.stack.is_empty() {
            return Err(self.err("stack underflow"));
        }
        Ok(self.stack.last().expect("checked above"))
    }

    fn pop_mark(&mut self) -> Result<Vec<Value>, PolicyError> {
        let m = self
            .marks
            .pop()
            .ok_or_else(|| self.err("no MARK on the stack"))?;
        Ok(self.stack.split_off(m))
    }

    fn memo_put(&mut self, key: u32) -> Result<(), PolicyError> {
        if self.memo.len() >= MAX_ITEMS {
            return Err(self.err("memo too large"));
        }
        let v = self.top()?.clone();
        self.memo.insert(key, v);
        Ok(())
    }

    fn memo_get(&mut self, key: u32) -> Result<(), PolicyError> {
        let v = self
            .memo
            .get(&key)
            .cloned()
            .ok_or_else(|| self.err(format!("memo key {key} was never stored")))?;
        self.push(v)
    }

    fn global(
        &mut self,
        module: String,
        name: String,
        allow: &dyn Allow,
    ) -> Result<(), PolicyError> {
        if !allow.allows(&module, &name) {
            return Err(PolicyError::ForbiddenGlobal {
                file: self.file.to_string(),
                global: format!("{module}.{name}"),
            });
        }
        self.push(Value::Global(Rc::new(Global { module, name })))
    }

    fn call(&mut self, f: Value, args: Vec<Value>) -> Result<(), PolicyError> {
        let class = match f {
            Value::Global(g) => g.as_ref().clone(),
            other => return Err(self.err(format!("cannot call a {}", other.kind()))),
        };
        let v = if class.module == "collections" && class.name == "OrderedDict" {
            if !args.is_empty() {
                return Err(self.err("OrderedDict with arguments is not supported"));
            }
            Value::Dict(Rc::new(RefCell::new(Vec::new())))
        } else {
            Value::Object(Rc::new(RefCell::new(Object {
                class,
                args,
                state: None,
            })))
        };
        self.push(v)
    }

    fn set_items(&mut self, items: Vec<Value>) -> Result<(), PolicyError> {
        if items.len() & 1 == 1 {
            return Err(self.err("odd number of items for SETITEMS"));
        }
        let target = self.top()?.clone();
        match target {
            Value::Dict(d) => {
                let mut d = d.borrow_mut();
                let mut it = items.into_iter();
                while let (Some(k), Some(v)) = (it.next(), it.next()) {
                    if let Some(slot) = d.iter_mut().find(|(old, _)| same_key(old, &k)) {
                        slot.1 = v;
                    } else {
                        d.push((k, v));
                    }
                }
                Ok(())
            }
            other => Err(self.err(format!("SETITEM on a {}", other.kind()))),
        }
    }

    fn run(&mut self, allow: &dyn Allow) -> Result<Value, PolicyError> {
        loop {
            let at = self.pos;
            let op = self.u8()?;
            if matches!(
                op,
                b't' | 0x85
                    ..=0x87 | b'l' | b'a' | b'e' | b'd' | b's' | b'u' | b'R' | 0x81 | b'b' | b'Q'
            ) {
                self.nesting_ops += 1;
                if self.nesting_ops > MAX_NESTING_OPS {
                    return Err(self.err(format!(
                        "more than {MAX_NESTING_OPS} nesting operations; refusing"
                    )));
                }
            }
            match op {
                0x80 => {
                    let v = self.u8()?; // PROTO
                    if v > 5 {
                        return Err(self.err(format!("pickle protocol {v} is not supported")));
                    }
                }
                0x95 => {
                    self.le::<8>()?; // FRAME: length is advisory
                }
                b'.' => return self.pop(), // STOP
                b'(' => self.marks.push(self.stack.len()),
                b'0' => {
                    self.pop()?;
                }
                b'1' => {
                    self.pop_mark()?;
                }
                b'2' => {
                    let v = self.top()?.clone();
                    self.push(v)?;
                }
                b'N' => self.push(Value::None)?,
                0x88 => self.push(Value::Bool(true))?,
                0x89 => self.push(Value::Bool(false))?,
                b'J' => {
                    let v = i32::from_le_bytes(self.le()?);
                    self.push(Value::Int(v as i64))?
                }
                b'K' => {
                    let v = self.u8()?;
                    self.push(Value::Int(v as i64))?
                }
                b'M' => {
                    let v = u16::from_le_bytes(self.le()?);
                    self.push(Value::Int(v as i64))?
                }
                0x8a => {
                    let n = self.u8()? as usize; // LONG1
                    let b = self.take(n)?.to_vec();
                    if n > 8 {
                        return Err(self.err("integer wider than 64 bits"));
                    }
                    let mut full = if b.last().is_some_and(|&x| x & 0x80 != 0) {
                        [0xffu8; 8]
                    } else {
                        [0u8; 8]
                    };
                    full[..n].copy_from_slice(&b);
                    self.push(Value::Int(i64::from_le_bytes(full)))?
                }
                b'G' => {
                    let v = f64::from_be_bytes(self.le()?);
                    self.push(Value::Float(v))?
                }
                b'X' => {
                    let n = u32::from_le_bytes(self.le()?) as u64;
                    let n = self.len_u64(n)?;
                    let v = self.utf8(n)?;
                    self.push(v)?
                }
                0x8c => {
                    let n = self.u8()? as usize;
                    let v = self.utf8(n)?;
                    self.push(v)?
                }
                0x8d => {
                    let n = u64::from_le_bytes(self.le()?);
                    let n = self.len_u64(n)?;
                    let v = self.utf8(n)?;
                    self.push(v)?
                }
                b'B' | b'C' | 0x8e => {
                    let n = match op {
                        b'B' => u32::from_le_bytes(self.le()?) as u64,
                        b'C' => self.u8()? as u64,
                        _ => u64::from_le_bytes(self.le()?),
                    };
                    let n = self.len_u64(n)?;
                    let b = self.take(n)?.to_vec();
                    self.push(Value::Bytes(Rc::new(b)))?
                }
                b')' => self.push(Value::Tuple(Rc::new(Vec::new())))?,
                b't' => {
                    let items = self.pop_mark()?;
                    self.push(Value::Tuple(Rc::new(items)))?
                }
                0x85..=0x87 => {
                    let n = (op - 0x84) as usize;
                    let mut items = Vec::with_capacity(n);
                    for _ in 0..n {
                        items.push(self.pop()?);
                    }
                    items.reverse();
                    self.push(Value::Tuple(Rc::new(items)))?
                }
                b']' => self.push(Value::List(Rc::new(RefCell::new(Vec::new()))))?,
                b'l' => {
                    let items = self.pop_mark()?;
                    self.push(Value::List(Rc::new(RefCell::new(items))))?
                }
                b'a' | b'e' => {
                    let items = if op == b'a' {
                        vec![self.pop()?]
                    } else {
                        self.pop_mark()?
                    };
                    match self.top()? {
                        Value::List(l) => l.borrow_mut().extend(items),
                        other => {
                            let k = other.kind();
                            return Err(self.err(format!("APPEND on a {k}")));
                        }
                    }
                }
                b'}' => self.push(Value::Dict(Rc::new(RefCell::new(Vec::new()))))?,
                b'd' => {
                    let items = self.pop_mark()?;
                    self.push(Value::Dict(Rc::new(RefCell::new(Vec::new()))))?;
                    self.set_items(items)?
                }
                b's' => {
                    let v = self.pop()?;
                    let k = self.pop()?;
                    self.set_items(vec![k, v])?
                }
                b'u' => {
                    let items = self.pop_mark()?;
                    self.set_items(items)?
                }
                b'h' => {
                    let k = self.u8()? as u32;
                    self.memo_get(k)?
                }
                b'j' => {
                    let k = u32::from_le_bytes(self.le()?);
                    self.memo_get(k)?
                }
                b'q' => {
                    let k = self.u8()? as u32;
                    self.memo_put(k)?
                }
                b'r' => {
                    let k = u32::from_le_bytes(self.le()?);
                    self.memo_put(k)?
                }
                0x94 => {
                    let k = self.memo.len() as u32;
                    self.memo_put(k)?
                }
                b'c' => {
                    let module = self.line()?;
                    let name = self.line()?;
                    self.global(module, name, allow)?
                }
                0x93 => {
                    let name = self.pop()?;
                    let module = self.pop()?;
                    match (module, name) {
                        (Value::Str(m), Value::Str(n)) => self.global(m, n, allow)?,
                        _ => return Err(self.err("STACK_GLOBAL needs two strings")),
                    }
                }
                b'R' => {
                    let args = self.pop()?;
                    let f = self.pop()?;
                    let args = match args {
                        Value::Tuple(t) => t.as_ref().clone(),
                        other => {
                            return Err(self.err(format!("REDUCE arguments are a {}", other.kind())))
                        }
                    };
                    self.call(f, args)?
                }
                0x81 => {
                    let args = self.pop()?; // NEWOBJ
                    let cls = self.pop()?;
                    let args = args
                        .items()
                        .ok_or_else(|| self.err("NEWOBJ arguments are not a tuple"))?;
                    self.call(cls, args)?
                }
                b'b' => {
                    let state = self.pop()?;
                    match self.top()? {
                        Value::Object(o) => o.borrow_mut().state = Some(state),
                        // OrderedDict attributes such as torch's `_metadata`: ignored.
                        Value::Dict(_) => {}
                        other => {
                            let k = other.kind();
                            return Err(self.err(format!("BUILD on a {k}")));
                        }
                    }
                }
                b'Q' => {
                    if !self.allow_persid {
                        return Err(self.err("persistent ids are not allowed in this file"));
                    }
                    let pid = self.pop()?;
                    self.push(Value::PersId(Rc::new(pid)))?
                }
                other => {
                    self.pos = at;
                    return Err(self.err(format!(
                        "opcode 0x{other:02x} ({}) is not supported by this restricted reader",
                        opcode_name(other)
                    )));
                }
            }
        }
    }
}

fn same_key(a: &Value, b: &Value) -> bool {
    match (a, b) {
        (Value::Str(x), Value::Str(y)) => x == y,
        (Value::Int(x), Value::Int(y)) => x == y,
        _ => false,
    }
}

fn opcode_name(op: u8) -> &'static str {
    match op {
        b'i' => "INST",
        b'o' => "OBJ",
        b'P' => "PERSID",
        0x82..=0x84 => "EXT",
        0x92 => "NEWOBJ_EX",
        b'I' => "INT",
        b'L' => "LONG",
        b'F' => "FLOAT",
        b'S' => "STRING",
        b'V' => "UNICODE",
        b'T' | b'U' => "BINSTRING",
        b'g' => "GET",
        b'p' => "PUT",
        0x8b => "LONG4",
        0x8f => "EMPTY_SET",
        0x90 => "ADDITEMS",
        0x91 => "FROZENSET",
        0x96 => "BYTEARRAY8",
        0x97 => "NEXT_BUFFER",
        0x98 => "READONLY_BUFFER",
        _ => "unknown",
    }
}

/// Unpickles `data` (named `file` in errors), resolving only globals that `allow` accepts.
/// `allow_persid` enables BINPERSID (needed for torch storages).
pub fn unpickle(
    data: &[u8],
    file: &str,
    allow: &dyn Allow,
    allow_persid: bool,
) -> Result<Value, PolicyError> {
    let mut m = Machine {
        data,
        pos: 0,
        file,
        stack: Vec::new(),
        marks: Vec::new(),
        memo: std::collections::HashMap::new(),
        allow_persid,
        nesting_ops: 0,
    };
    m.run(allow)
}
