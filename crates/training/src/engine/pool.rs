//! The engine's threads: its rayon pool, and the fork of the two groups (the calling thread
//! runs the first while a task on the pool runs the second, or both one after the other on the
//! calling thread).

use std::sync::Arc;

use super::buffers::Group;
use crate::Result;

/// `f` on every group, in group order of the results: the two groups forked ([`join`]) when
/// there are two, else one after the other.
pub(super) fn each_group<R: Send>(
    groups: &mut [Group],
    pool: Option<&rayon::ThreadPool>,
    f: impl Fn(&mut Group) -> R + Sync,
) -> Vec<R> {
    match groups {
        [g0, g1] => {
            let (a, b) = join(pool, || f(g0), || f(g1));
            vec![a, b]
        }
        gs => gs.iter_mut().map(f).collect(),
    }
}

/// With a pool, `a` on the calling thread while `b` runs as a task spawned on `pool`
/// (`ThreadPool::in_place_scope`, which returns when both are done); else `a` then `b` here.
///
/// Not `pool.install(|| rayon::join(a, b))`: there the calling thread sleeps while one pool
/// worker is woken to start `a` and another to steal `b`; here the caller starts `a` at once and
/// only `b` waits for a woken worker (measured on the 2-core VM, docs/performance.md).
fn join<RA: Send, RB: Send>(
    pool: Option<&rayon::ThreadPool>,
    a: impl FnOnce() -> RA + Send,
    b: impl FnOnce() -> RB + Send,
) -> (RA, RB) {
    match pool {
        Some(pool) => {
            let mut rb = None;
            let ra = pool.in_place_scope(|s| {
                s.spawn(|_| rb = Some(b()));
                a()
            });
            (ra, rb.expect("in_place_scope waits for its spawned task"))
        }
        None => {
            let ra = a();
            (ra, b())
        }
    }
}

/// The engine's rayon pool for `threads` threads: `threads - 1` workers (the calling thread runs
/// one group, [`join`]); `None` for 1 thread (everything on the calling thread).
///
/// # Errors
/// [`crate::Error::Data`] if the thread pool cannot be created.
pub(super) fn for_threads(threads: usize) -> Result<Option<Arc<rayon::ThreadPool>>> {
    if threads <= 1 {
        return Ok(None);
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads - 1)
        .thread_name(|i| format!("kdmp-engine-{i}"))
        .build()
        .map_err(|e| crate::Error::Data {
            what: format!("cannot start {threads} engine threads: {e}"),
        })?;
    Ok(Some(Arc::new(pool)))
}
