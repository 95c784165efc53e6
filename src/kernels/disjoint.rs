//! A raw pointer shared by parallel workers that each write their own disjoint part of one
//! buffer (column blocks of a row-major plane, for example), which safe slices cannot express.

/// The base pointer of a buffer whose parallel workers each touch only their own elements.
///
/// Whoever makes one promises that no two workers access the same element through it and that
/// the borrow it came from outlives the parallel loop; every dereference is `unsafe` and states
/// which disjoint part it touches.
#[derive(Clone, Copy)]
pub(crate) struct DisjointPtr<T>(*mut T);

// SAFETY: the workers given a `DisjointPtr` access disjoint elements (the maker's promise above),
// so sending or sharing the pointer is as safe as sending `&mut` borrows of those parts.
unsafe impl<T: Send> Send for DisjointPtr<T> {}
// SAFETY: as above.
unsafe impl<T: Send> Sync for DisjointPtr<T> {}

impl<T> DisjointPtr<T> {
    /// The base of `data`.
    pub(crate) fn new(data: &mut [T]) -> Self {
        Self(data.as_mut_ptr())
    }

    /// The pointer (a method, so closures capture the whole `Send + Sync` wrapper).
    pub(crate) fn get(self) -> *mut T {
        self.0
    }
}
