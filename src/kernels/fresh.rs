//! Output buffers written once by a kernel's parallel pass, without a zeroing pass first.
//!
//! `vec![0; n]` zeroes an image-sized buffer before a kernel writes every element of it again.
//! The service keeps freed buffers in the heap (`src/main.rs`), so that zeroing is a `memset` of
//! reused memory: an extra write of the whole output through memory. Measured here: 4-7 ms of
//! CPU for the four 16 MiB planes of a 2048² gradient (even zeroed band by band just before the
//! kernel wrote them, the way `rep stosb` writes large blocks costs that much), 0.3-0.5 ms for a
//! 4 MiB 8-bit image. A [`Fresh`] buffer is allocated and not touched; the kernel writes every
//! element through `MaybeUninit` and then claims the vector with [`Fresh::assume_init`].

use std::mem::MaybeUninit;

use rayon::prelude::*;

/// An allocated, uninitialised buffer of `len` elements.
pub struct Fresh<T> {
    buf: Vec<T>,
    len: usize,
}

impl<T: Copy + Send + Sync> Fresh<T> {
    /// `len` elements of capacity, none initialised.
    pub fn new(len: usize) -> Self {
        Self {
            buf: Vec::with_capacity(len),
            len,
        }
    }

    /// All `len` elements, to be written.
    pub fn slots(&mut self) -> &mut [MaybeUninit<T>] {
        &mut self.buf.spare_capacity_mut()[..self.len]
    }

    /// The buffer in consecutive bands of `size` elements (the last may be shorter), as
    /// `par_chunks_mut` of a vector would give them.
    ///
    /// # Panics
    /// When `size` is zero.
    pub fn par_chunks_mut(&mut self, size: usize) -> rayon::slice::ChunksMut<'_, MaybeUninit<T>> {
        self.slots().par_chunks_mut(size)
    }

    /// The vector of the written elements.
    ///
    /// # Safety
    /// Every one of the `len` elements must have been written (through [`Fresh::slots`] or the
    /// bands of [`Fresh::par_chunks_mut`]).
    pub unsafe fn assume_init(mut self) -> Vec<T> {
        // SAFETY: `len <= capacity`, and the caller guarantees all `len` are initialised.
        unsafe { self.buf.set_len(self.len) };
        self.buf
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bands_cover_the_buffer_once() {
        for (len, size) in [(0, 3), (1, 1), (10, 3), (10, 10), (10, 64), (1 << 16, 1000)] {
            let mut f = Fresh::<u32>::new(len);
            f.par_chunks_mut(size).enumerate().for_each(|(b, c)| {
                for (i, v) in c.iter_mut().enumerate() {
                    v.write((b * size + i) as u32);
                }
            });
            // SAFETY: the bands cover `0..len` and every element of each was written.
            let v = unsafe { f.assume_init() };
            assert_eq!(v, (0..len as u32).collect::<Vec<_>>());
        }
    }

    #[test]
    fn zipped_bands_line_up() {
        let (mut a, mut b) = (Fresh::<u8>::new(7), Fresh::<f32>::new(7));
        a.par_chunks_mut(2)
            .zip(b.par_chunks_mut(2))
            .for_each(|(x, y)| {
                x.iter_mut().for_each(|v| _ = v.write(1));
                y.iter_mut().for_each(|v| _ = v.write(2.0));
            });
        // SAFETY: both loops wrote every element of every band.
        let (a, b) = unsafe { (a.assume_init(), b.assume_init()) };
        assert_eq!(a, vec![1; 7]);
        assert_eq!(b, vec![2.0; 7]);
    }
}
