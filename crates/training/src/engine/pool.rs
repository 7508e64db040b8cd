//! The engine's threads: its rayon pool, and the fork of the two groups (`rayon::join` on the
//! pool, or one after the other on the calling thread).

use std::sync::Arc;

use super::NativeEngine;
use crate::Result;

/// `rayon::join` on the current pool when `par`, else `a` then `b` on this thread.
pub(super) fn join<RA: Send, RB: Send>(
    par: bool,
    a: impl FnOnce() -> RA + Send,
    b: impl FnOnce() -> RB + Send,
) -> (RA, RB) {
    if par {
        rayon::join(a, b)
    } else {
        let ra = a();
        (ra, b())
    }
}

impl NativeEngine {
    /// Runs the engine on `threads` threads (a dedicated rayon pool; 1: everything on the calling
    /// thread). The trajectories are split into two fixed groups whatever the count (the first
    /// `ceil(L/2)`, then the rest); each group runs its whole pipeline (encoder, fits, rollouts,
    /// decoder, and their backward passes) on its own buffers, and the two groups' loss sums and
    /// parameter gradients are added in group order, so the results are bit-identical for every
    /// thread count.
    ///
    /// # Errors
    /// [`crate::Error::Data`] if the thread pool cannot be created.
    pub fn with_threads(mut self, threads: usize) -> Result<Self> {
        self.pool = if threads <= 1 {
            None
        } else {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .thread_name(|i| format!("kdmp-engine-{i}"))
                .build()
                .map_err(|e| crate::Error::Data {
                    what: format!("cannot start {threads} engine threads: {e}"),
                })?;
            Some(Arc::new(pool))
        };
        Ok(self)
    }

    /// Threads the engine runs on.
    pub fn threads(&self) -> usize {
        self.pool.as_ref().map_or(1, |p| p.current_num_threads())
    }

    /// Runs `f` on the engine's pool (or here), telling it whether to fork.
    pub(super) fn run<R: Send>(&mut self, f: impl FnOnce(&mut Self, bool) -> R + Send) -> R {
        match self.pool.clone() {
            Some(pool) => pool.install(|| f(self, true)),
            None => f(self, false),
        }
    }
}
