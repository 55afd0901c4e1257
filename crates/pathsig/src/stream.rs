//! A running signature that points are pushed into one at a time or in chunks.

use crate::error::SigError;
use crate::kernel::{self, Workspace};
use crate::layout::{check_finite, zeros, Layout};
use crate::scalar::Scalar;
use crate::tensor;

/// The signature of the path pushed so far, updated with Chen's identity.
///
/// ```
/// use pathsig::Signature;
/// let mut s = Signature::<f64>::new(2, 3).unwrap();
/// s.push(&[0.0, 0.0]).unwrap();
/// s.push_chunk(&[1.0, 0.0, 1.0, 1.0]).unwrap();
/// let whole = pathsig::signature(&[0.0, 0.0, 1.0, 0.0, 1.0, 1.0], 2, 3).unwrap();
/// assert_eq!(s.values(), whole);
/// ```
#[derive(Debug, Clone)]
pub struct Signature<T: Scalar> {
    lay: Layout,
    /// The signature in the kernel's internal word order.
    data: Vec<T>,
    first: Option<Vec<T>>,
    last: Option<Vec<T>>,
    points: usize,
    ws: Workspace<T>,
}

impl<T: Scalar> Signature<T> {
    /// An empty running signature (no points yet; the signature is zero).
    pub fn new(d: usize, depth: usize) -> Result<Self, SigError> {
        let lay = Layout::new(d, depth)?;
        let data = zeros(lay.len(), d, depth)?;
        let ws = Workspace::new(&lay);
        Ok(Self {
            lay,
            data,
            first: None,
            last: None,
            points: 0,
            ws,
        })
    }

    /// Path dimension.
    pub fn dim(&self) -> usize {
        self.lay.d
    }

    /// Truncation depth.
    pub fn depth(&self) -> usize {
        self.lay.depth
    }

    /// Length of the signature, `d + ... + d^depth`.
    pub fn len(&self) -> usize {
        self.data.len()
    }

    /// Always false: a signature has at least one element.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// Number of points pushed so far (including those of combined signatures).
    pub fn num_points(&self) -> usize {
        self.points
    }

    /// The last point of the path so far, if any.
    pub fn last_point(&self) -> Option<&[T]> {
        self.last.as_deref()
    }

    /// The current signature, iisignature's layout.
    pub fn values(&self) -> Vec<T> {
        let mut out = vec![T::ZERO; self.data.len()];
        self.ws.to_public(&self.data, &mut out);
        out
    }

    /// Writes the current signature (iisignature's layout) into `out`, of length [`Self::len`].
    pub fn write_values(&self, out: &mut [T]) -> Result<(), SigError> {
        if out.len() != self.data.len() {
            return Err(SigError::BadLength {
                what: "out",
                expected: self.data.len(),
                got: out.len(),
            });
        }
        self.ws.to_public(&self.data, out);
        Ok(())
    }

    /// Forgets all points; the signature is zero again.
    pub fn reset(&mut self) {
        self.data.iter_mut().for_each(|x| *x = T::ZERO);
        self.first = None;
        self.last = None;
        self.points = 0;
    }

    /// Appends one point.
    pub fn push(&mut self, point: &[T]) -> Result<(), SigError> {
        if point.len() != self.lay.d {
            return Err(SigError::BadLength {
                what: "point",
                expected: self.lay.d,
                got: point.len(),
            });
        }
        self.push_chunk(point)
    }

    /// Appends several points, `(m, d)` row-major (`m` may be 0).
    pub fn push_chunk(&mut self, points: &[T]) -> Result<(), SigError> {
        let d = self.lay.d;
        if !points.len().is_multiple_of(d) {
            return Err(SigError::RaggedPath {
                len: points.len(),
                d,
            });
        }
        if points.is_empty() {
            return Ok(());
        }
        check_finite("points", points)?;
        let (start, rest) = match &self.last {
            Some(l) => (l.clone(), points),
            None => {
                self.first = Some(points[..d].to_vec());
                (points[..d].to_vec(), &points[d..])
            }
        };
        kernel::extend_internal(&self.lay, &mut self.ws, &mut self.data, &start, rest);
        self.last = Some(points[points.len() - d..].to_vec());
        self.points += points.len() / d;
        Ok(())
    }

    /// Appends the path of `other`, translated to start where this one ends: the signature
    /// becomes the truncated tensor product `self (x) other` (Chen's identity).
    pub fn combine(&mut self, other: &Signature<T>) -> Result<(), SigError> {
        if self.lay != other.lay {
            return Err(SigError::ShapeMismatch {
                d1: self.lay.d,
                k1: self.lay.depth,
                d2: other.lay.d,
                k2: other.lay.depth,
            });
        }
        let (Some(of), Some(ol)) = (&other.first, &other.last) else {
            return Ok(());
        };
        match &self.last {
            None => {
                self.data.copy_from_slice(&other.data);
                self.points = 0;
                self.first = other.first.clone();
                self.last = other.last.clone();
            }
            Some(l) => {
                let prod =
                    tensor::chen_product_unchecked(&self.lay, &self.values(), &other.values());
                self.ws.to_internal(&prod, &mut self.data);
                let new_last = l
                    .iter()
                    .zip(ol)
                    .zip(of)
                    .map(|((&a, &b), &c)| a + (b - c))
                    .collect();
                self.last = Some(new_last);
            }
        }
        self.points += other.points;
        Ok(())
    }
}

/// The signature of the concatenation of two paths from their signatures `a` and `b`
/// (each of length [`crate::sig_length`]`(d, depth)`): the truncated tensor product.
pub fn sig_combine<T: Scalar>(
    a: &[T],
    b: &[T],
    d: usize,
    depth: usize,
) -> Result<Vec<T>, SigError> {
    let lay = Layout::new(d, depth)?;
    for (what, x) in [("a", a), ("b", b)] {
        if x.len() != lay.len() {
            return Err(SigError::BadLength {
                what,
                expected: lay.len(),
                got: x.len(),
            });
        }
        check_finite(what, x)?;
    }
    Ok(tensor::chen_product_unchecked(&lay, a, b))
}
