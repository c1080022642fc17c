//! A raw output pointer that rayon tasks share.

/// A pointer into one output buffer that parallel tasks may share: each task writes a disjoint
/// block of it, which the callers state where they use it.
#[derive(Clone, Copy)]
pub(crate) struct SharedOut<T>(pub(crate) *mut T);

// SAFETY: the pointer is only dereferenced through `at`, by tasks that write disjoint blocks of
// a buffer that outlives them (each use says which).
#[allow(unsafe_code)]
unsafe impl<T> Send for SharedOut<T> {}
// SAFETY: as above.
#[allow(unsafe_code)]
unsafe impl<T> Sync for SharedOut<T> {}

impl<T> SharedOut<T> {
    /// The pointer `offset` elements on (a method, so closures capture the wrapper, not the raw
    /// pointer).
    pub(crate) fn at(self, offset: usize) -> *mut T {
        self.0.wrapping_add(offset)
    }
}
