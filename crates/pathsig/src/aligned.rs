//! Zero-initialised buffers whose first element is 64-byte aligned (one cache line), so that
//! 512-bit loads and stores of whole registers never straddle two cache lines.

use crate::scalar::Scalar;
use std::ops::{Deref, DerefMut};

const ALIGN: usize = 64;

/// A fixed-length buffer of `T`, 64-byte aligned, dereferencing to a slice.
#[derive(Debug, Clone)]
pub(crate) struct AlignedBuf<T> {
    raw: Vec<T>,
    off: usize,
    len: usize,
}

impl<T: Scalar> AlignedBuf<T> {
    /// `len` zeros.
    pub(crate) fn zeros(len: usize) -> Self {
        let pad = ALIGN / std::mem::size_of::<T>();
        let raw = vec![T::ZERO; len + pad];
        let addr = raw.as_ptr() as usize;
        let off = ((ALIGN - addr % ALIGN) % ALIGN) / std::mem::size_of::<T>();
        Self { raw, off, len }
    }
}

impl<T> Deref for AlignedBuf<T> {
    type Target = [T];
    fn deref(&self) -> &[T] {
        &self.raw[self.off..self.off + self.len]
    }
}

impl<T> DerefMut for AlignedBuf<T> {
    fn deref_mut(&mut self) -> &mut [T] {
        &mut self.raw[self.off..self.off + self.len]
    }
}
