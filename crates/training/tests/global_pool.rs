//! [`training::init_global_pool`] in a process of its own (the global pool is process-wide, so
//! this test must not share a binary with tests that use rayon).

use training::{init_global_pool, GlobalPool, DEFAULT_GLOBAL_THREADS, RAYON_THREADS_VAR};

/// The first call sizes the global pool to the default (unless the variable is set); a second
/// call leaves it as it is.
#[test]
fn the_global_pool_is_sized_once_to_the_default() {
    let first = init_global_pool();
    if std::env::var_os(RAYON_THREADS_VAR).is_some() {
        assert_eq!(first, GlobalPool::FromEnvironment);
        return;
    }
    assert_eq!(first, GlobalPool::Built);
    assert_eq!(rayon::current_num_threads(), DEFAULT_GLOBAL_THREADS);
    assert_eq!(init_global_pool(), GlobalPool::AlreadyBuilt);
    assert_eq!(rayon::current_num_threads(), DEFAULT_GLOBAL_THREADS);
}
