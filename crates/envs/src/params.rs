//! Keyword options of an env spec such as `Ant-v5:include_cfrc_ext_in_observation=false`.

use crate::EnvError;

/// The value of one option.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Value {
    /// A real number (`inf`/`-inf` allowed).
    F64(f64),
    /// `true`/`false` (also `1`/`0`, `True`/`False`).
    Bool(bool),
    /// A positive integer.
    Count(usize),
    /// An interval written `low..high`, e.g. `0.7..inf`.
    Range(f64, f64),
}

impl Value {
    fn expected(&self) -> &'static str {
        match self {
            Value::F64(_) => "a number",
            Value::Bool(_) => "true or false",
            Value::Count(_) => "a positive integer",
            Value::Range(..) => "an interval low..high (e.g. 0.7..inf)",
        }
    }

    fn parse_like(&self, s: &str) -> Option<Value> {
        let num = |t: &str| t.trim().parse::<f64>().ok().filter(|v| !v.is_nan());
        match self {
            Value::F64(_) => num(s).map(Value::F64),
            Value::Bool(_) => match s.trim() {
                "true" | "True" | "1" => Some(Value::Bool(true)),
                "false" | "False" | "0" => Some(Value::Bool(false)),
                _ => None,
            },
            Value::Count(_) => s
                .trim()
                .parse::<usize>()
                .ok()
                .filter(|&n| n > 0)
                .map(Value::Count),
            Value::Range(..) => {
                let (a, b) = s.split_once("..")?;
                let (a, b) = (num(a)?, num(b)?);
                (a <= b).then_some(Value::Range(a, b))
            }
        }
    }

    fn show(&self) -> String {
        match self {
            Value::F64(v) => format!("{v}"),
            Value::Bool(v) => format!("{v}"),
            Value::Count(v) => format!("{v}"),
            Value::Range(a, b) => format!("{a}..{b}"),
        }
    }
}

/// An option an env accepts, with its Gymnasium default.
#[derive(Debug, Clone, Copy)]
pub(crate) struct ParamDef {
    pub name: &'static str,
    pub default: Value,
}

/// Shorthand for a [`ParamDef`].
pub(crate) const fn def(name: &'static str, default: Value) -> ParamDef {
    ParamDef { name, default }
}

/// The resolved options of one env.
#[derive(Debug, Clone)]
pub(crate) struct Params {
    values: Vec<(&'static str, Value)>,
}

impl Params {
    /// Resolves `options` (`name=value` strings) against `defs`.
    pub fn parse(env: &str, defs: &[ParamDef], options: &[&str]) -> Result<Self, EnvError> {
        let mut values: Vec<(&'static str, Value)> =
            defs.iter().map(|d| (d.name, d.default)).collect();
        for opt in options {
            let (name, value) = opt.split_once('=').unwrap_or((opt, ""));
            let name = name.trim();
            let Some(slot) = values.iter_mut().find(|(n, _)| *n == name) else {
                return Err(EnvError::UnknownOption {
                    env: env.to_string(),
                    option: name.to_string(),
                    valid: describe(defs),
                });
            };
            slot.1 = slot
                .1
                .parse_like(value)
                .ok_or_else(|| EnvError::BadOption {
                    env: env.to_string(),
                    option: name.to_string(),
                    value: value.to_string(),
                    expected: slot.1.expected().to_string(),
                })?;
        }
        Ok(Self { values })
    }

    fn get(&self, name: &str) -> Value {
        self.values
            .iter()
            .find(|(n, _)| *n == name)
            .map(|(_, v)| *v)
            .unwrap_or(Value::F64(f64::NAN))
    }

    /// A real-valued option (NaN if the task forgot to define it).
    pub fn f64(&self, name: &str) -> f64 {
        match self.get(name) {
            Value::F64(v) => v,
            _ => f64::NAN,
        }
    }

    /// A boolean option.
    pub fn bool(&self, name: &str) -> bool {
        matches!(self.get(name), Value::Bool(true))
    }

    /// A count option (1 if undefined).
    pub fn count(&self, name: &str) -> usize {
        match self.get(name) {
            Value::Count(v) => v,
            _ => 1,
        }
    }

    /// An interval option.
    pub fn range(&self, name: &str) -> (f64, f64) {
        match self.get(name) {
            Value::Range(a, b) => (a, b),
            _ => (f64::NAN, f64::NAN),
        }
    }
}

/// `name=default` for every option, comma separated.
pub(crate) fn describe(defs: &[ParamDef]) -> String {
    defs.iter()
        .map(|d| format!("{}={}", d.name, d.default.show()))
        .collect::<Vec<_>>()
        .join(", ")
}
