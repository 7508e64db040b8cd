//! The program-wide thread preference: the size of rayon's global pool, chosen once per program
//! before any thread starts.
//!
//! Work that no explicit pool runs (a letter loop's `par_iter`, the evaluation's `rayon::join`
//! outside a caller's `ThreadPool::install`) runs on rayon's global pool. The workspace's
//! programs choose their parallelism explicitly where it pays: the native engine's own pool
//! ([`crate::RunConfig::threads`]) and the evaluation pools of [`crate::eval::FIT_THREADS`]
//! threads that `kdmp eval`, Python's `Model.eval` and xtask build. The global pool therefore has
//! [`DEFAULT_GLOBAL_THREADS`] thread unless the user sets `RAYON_NUM_THREADS`, which rayon then
//! reads itself. The pool is built with [`rayon::ThreadPoolBuilder::build_global`], not by
//! setting the environment variable: a library must not change the process environment, and
//! `set_var` is unsound while other threads may run. (candle reads `RAYON_NUM_THREADS` at each
//! CPU matmul to split it; no path of the workspace runs one, every model being f64 through the
//! autoencoder's fused faer op, so the variable's only effect was the global pool's size, which
//! this reproduces.)

/// Threads of rayon's global pool when `RAYON_NUM_THREADS` is not set
/// ([`init_global_pool`]): one, the calling thread's work stays on one worker, as the
/// programs have always run.
pub const DEFAULT_GLOBAL_THREADS: usize = 1;

/// The environment variable rayon reads for its global pool's size.
pub const RAYON_THREADS_VAR: &str = "RAYON_NUM_THREADS";

/// What [`init_global_pool`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GlobalPool {
    /// The global pool was built with [`DEFAULT_GLOBAL_THREADS`] threads.
    Built,
    /// `RAYON_NUM_THREADS` is set: rayon sizes the pool from it when first used.
    FromEnvironment,
    /// The global pool already existed (something used rayon first, or a second call): its size
    /// is unchanged.
    AlreadyBuilt,
}

/// Sizes rayon's global pool to [`DEFAULT_GLOBAL_THREADS`] unless `RAYON_NUM_THREADS` is set.
/// Call it first in `main` (and in a Python extension's module init), before any rayon work: the
/// global pool can be sized only once.
///
/// ```
/// let done = training::init_global_pool();
/// if done == training::GlobalPool::Built {
///     assert_eq!(rayon::current_num_threads(), training::DEFAULT_GLOBAL_THREADS);
/// }
/// ```
pub fn init_global_pool() -> GlobalPool {
    if std::env::var_os(RAYON_THREADS_VAR).is_some() {
        return GlobalPool::FromEnvironment;
    }
    match rayon::ThreadPoolBuilder::new()
        .num_threads(DEFAULT_GLOBAL_THREADS)
        .build_global()
    {
        Ok(()) => GlobalPool::Built,
        Err(_) => GlobalPool::AlreadyBuilt,
    }
}
