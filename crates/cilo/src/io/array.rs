//! The in-memory array: a shape and typed data in C order.

use super::error::ConvertError;

/// The element type of an array on disk.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dtype {
    /// `<f4`
    F32,
    /// `<f8`
    F64,
    /// `|b1`
    Bool,
    /// `<i8`
    I64,
    /// `<i4`
    I32,
    /// `|u1`
    U8,
}

impl Dtype {
    /// Bytes per element.
    pub fn size(self) -> usize {
        match self {
            Dtype::F32 | Dtype::I32 => 4,
            Dtype::F64 | Dtype::I64 => 8,
            Dtype::Bool | Dtype::U8 => 1,
        }
    }

    /// The numpy descriptor written to .npy headers.
    pub fn descr(self) -> &'static str {
        match self {
            Dtype::F32 => "<f4",
            Dtype::F64 => "<f8",
            Dtype::Bool => "|b1",
            Dtype::I64 => "<i8",
            Dtype::I32 => "<i4",
            Dtype::U8 => "|u1",
        }
    }

    /// The numpy name (`float32`, `bool`, ...).
    pub fn name(self) -> &'static str {
        match self {
            Dtype::F32 => "float32",
            Dtype::F64 => "float64",
            Dtype::Bool => "bool",
            Dtype::I64 => "int64",
            Dtype::I32 => "int32",
            Dtype::U8 => "uint8",
        }
    }
}

/// Typed element data of an array, in C (row-major) order.
#[derive(Debug, Clone, PartialEq)]
pub enum ArrayData {
    /// float32
    F32(Vec<f32>),
    /// float64
    F64(Vec<f64>),
    /// bool
    Bool(Vec<bool>),
    /// int64
    I64(Vec<i64>),
    /// int32
    I32(Vec<i32>),
    /// uint8
    U8(Vec<u8>),
}

impl ArrayData {
    /// The dtype of the data.
    pub fn dtype(&self) -> Dtype {
        match self {
            ArrayData::F32(_) => Dtype::F32,
            ArrayData::F64(_) => Dtype::F64,
            ArrayData::Bool(_) => Dtype::Bool,
            ArrayData::I64(_) => Dtype::I64,
            ArrayData::I32(_) => Dtype::I32,
            ArrayData::U8(_) => Dtype::U8,
        }
    }

    /// The numpy name of the dtype (`float32`, `bool`, ...).
    pub fn dtype_name(&self) -> &'static str {
        self.dtype().name()
    }

    /// Number of elements.
    pub fn len(&self) -> usize {
        match self {
            ArrayData::F32(v) => v.len(),
            ArrayData::F64(v) => v.len(),
            ArrayData::Bool(v) => v.len(),
            ArrayData::I64(v) => v.len(),
            ArrayData::I32(v) => v.len(),
            ArrayData::U8(v) => v.len(),
        }
    }

    /// True when there are no elements.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The same elements, borrowed.
    pub fn view(&self) -> ArrayRef<'_> {
        match self {
            ArrayData::F32(v) => ArrayRef::F32(v),
            ArrayData::F64(v) => ArrayRef::F64(v),
            ArrayData::Bool(v) => ArrayRef::Bool(v),
            ArrayData::I64(v) => ArrayRef::I64(v),
            ArrayData::I32(v) => ArrayRef::I32(v),
            ArrayData::U8(v) => ArrayRef::U8(v),
        }
    }
}

/// Borrowed element data of an array, in C order: what [`NpyView`] writes without a copy.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ArrayRef<'a> {
    /// float32
    F32(&'a [f32]),
    /// float64
    F64(&'a [f64]),
    /// bool
    Bool(&'a [bool]),
    /// int64
    I64(&'a [i64]),
    /// int32
    I32(&'a [i32]),
    /// uint8
    U8(&'a [u8]),
}

impl ArrayRef<'_> {
    /// The element type.
    pub fn dtype(&self) -> Dtype {
        match self {
            ArrayRef::F32(_) => Dtype::F32,
            ArrayRef::F64(_) => Dtype::F64,
            ArrayRef::Bool(_) => Dtype::Bool,
            ArrayRef::I64(_) => Dtype::I64,
            ArrayRef::I32(_) => Dtype::I32,
            ArrayRef::U8(_) => Dtype::U8,
        }
    }

    /// Number of elements.
    pub fn len(&self) -> usize {
        match self {
            ArrayRef::F32(v) => v.len(),
            ArrayRef::F64(v) => v.len(),
            ArrayRef::Bool(v) => v.len(),
            ArrayRef::I64(v) => v.len(),
            ArrayRef::I32(v) => v.len(),
            ArrayRef::U8(v) => v.len(),
        }
    }

    /// True when there are no elements.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// A borrowed n-dimensional array: `shape` and C-order data that another structure owns, for
/// writing large arrays (a run's I_s) without copying them first.
#[derive(Debug, Clone, PartialEq)]
pub struct NpyView<'a> {
    /// Dimensions; `[]` is a scalar (one element).
    pub shape: Vec<usize>,
    /// The elements; their number should equal the product of `shape` (writing checks it).
    pub data: ArrayRef<'a>,
}

impl<'a> NpyView<'a> {
    /// A borrowed float32 array.
    pub fn f32(shape: Vec<usize>, data: &'a [f32]) -> Self {
        NpyView {
            shape,
            data: ArrayRef::F32(data),
        }
    }
}

/// An n-dimensional array as stored in a .npy file: `shape` (empty for a scalar) and C-order data.
#[derive(Debug, Clone, PartialEq)]
pub struct NpyArray {
    /// Dimensions; `[]` is a scalar (one element).
    pub shape: Vec<usize>,
    /// The elements in C order; `data.len()` equals the product of `shape`.
    pub data: ArrayData,
}

impl NpyArray {
    /// The array, borrowed.
    pub fn view(&self) -> NpyView<'_> {
        NpyView {
            shape: self.shape.clone(),
            data: self.data.view(),
        }
    }

    /// A float64 array. The shape's product should equal `data.len()`; writing checks it.
    pub fn from_f64(shape: Vec<usize>, data: Vec<f64>) -> Self {
        NpyArray {
            shape,
            data: ArrayData::F64(data),
        }
    }

    /// A float32 array.
    pub fn from_f32(shape: Vec<usize>, data: Vec<f32>) -> Self {
        NpyArray {
            shape,
            data: ArrayData::F32(data),
        }
    }

    /// A bool array.
    pub fn from_bool(shape: Vec<usize>, data: Vec<bool>) -> Self {
        NpyArray {
            shape,
            data: ArrayData::Bool(data),
        }
    }

    /// An int64 array.
    pub fn from_i64(shape: Vec<usize>, data: Vec<i64>) -> Self {
        NpyArray {
            shape,
            data: ArrayData::I64(data),
        }
    }

    /// A float64 scalar (shape `()`).
    pub fn scalar_f64(value: f64) -> Self {
        Self::from_f64(Vec::new(), vec![value])
    }

    /// The dtype.
    pub fn dtype(&self) -> Dtype {
        self.data.dtype()
    }

    /// The numpy name of the dtype.
    pub fn dtype_name(&self) -> &'static str {
        self.data.dtype_name()
    }

    /// Number of dimensions (0 for a scalar).
    pub fn ndim(&self) -> usize {
        self.shape.len()
    }

    /// Number of elements.
    pub fn len(&self) -> usize {
        self.data.len()
    }

    /// True when there are no elements.
    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }

    /// The elements as f64: floats and integers convert (int64 only where exact), bool does not.
    pub fn to_f64(&self) -> Result<Vec<f64>, ConvertError> {
        const WANTED: &str = "float64";
        match &self.data {
            ArrayData::F64(v) => Ok(v.clone()),
            ArrayData::F32(v) => Ok(v.iter().map(|&x| f64::from(x)).collect()),
            ArrayData::I32(v) => Ok(v.iter().map(|&x| f64::from(x)).collect()),
            ArrayData::U8(v) => Ok(v.iter().map(|&x| f64::from(x)).collect()),
            ArrayData::I64(v) => v
                .iter()
                .enumerate()
                .map(|(index, &x)| {
                    if x.unsigned_abs() <= 1u64 << 53 {
                        Ok(x as f64)
                    } else {
                        Err(ConvertError::Value {
                            index,
                            value: x.to_string(),
                            wanted: WANTED,
                        })
                    }
                })
                .collect(),
            ArrayData::Bool(_) => Err(ConvertError::Dtype {
                found: self.dtype_name(),
                wanted: WANTED,
            }),
        }
    }

    /// The elements as bool: bool arrays, and integer arrays holding only 0 and 1.
    pub fn to_bool(&self) -> Result<Vec<bool>, ConvertError> {
        fn ints<T: Copy + Into<i64> + ToString>(v: &[T]) -> Result<Vec<bool>, ConvertError> {
            v.iter()
                .enumerate()
                .map(|(index, &x)| match x.into() {
                    0 => Ok(false),
                    1 => Ok(true),
                    _ => Err(ConvertError::Value {
                        index,
                        value: x.to_string(),
                        wanted: "bool",
                    }),
                })
                .collect()
        }
        match &self.data {
            ArrayData::Bool(v) => Ok(v.clone()),
            ArrayData::U8(v) => ints(v),
            ArrayData::I32(v) => ints(v),
            ArrayData::I64(v) => ints(v),
            ArrayData::F32(_) | ArrayData::F64(_) => Err(ConvertError::Dtype {
                found: self.dtype_name(),
                wanted: "bool",
            }),
        }
    }

    /// The single value of a one-element array (shape `()`, `(1,)`, `(1, 1)`, ...) as f64.
    pub fn scalar(&self) -> Result<f64, ConvertError> {
        if self.len() != 1 {
            return Err(ConvertError::NotScalar {
                shape: self.shape.clone(),
            });
        }
        Ok(self.to_f64()?[0])
    }
}
