//! Evaluations on local threads: the one work-sharing loop the worker's batches, the
//! coordinator's local generations and the generalisation episodes all use.
//!
//! Each thread takes the next unclaimed item until none is left, so a slow episode holds
//! up one thread, not a fixed share of the batch; results come back in item order, so
//! nothing downstream depends on the thread count or on which thread ran what.

use std::sync::atomic::{AtomicUsize, Ordering};

/// `f` applied to every item on up to `threads` threads (one: in line, no thread
/// spawned), results in item order.
pub fn map_in_order<T: Sync, R: Send>(items: &[T], threads: usize, f: impl Fn(&T) -> R + Sync) -> Vec<R> {
    let threads = threads.clamp(1, items.len().max(1));
    if threads == 1 {
        return items.iter().map(f).collect();
    }
    let next = AtomicUsize::new(0);
    let mut done: Vec<(usize, R)> = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..threads)
            .map(|_| {
                scope.spawn(|| {
                    let mut out = Vec::new();
                    loop {
                        let i = next.fetch_add(1, Ordering::Relaxed);
                        let Some(item) = items.get(i) else { break };
                        out.push((i, f(item)));
                    }
                    out
                })
            })
            .collect();
        handles.into_iter().flat_map(|h| h.join().expect("evaluation thread")).collect()
    });
    done.sort_by_key(|(i, _)| *i);
    done.into_iter().map(|(_, r)| r).collect()
}

#[cfg(test)]
mod tests {
    use super::map_in_order;

    #[test]
    fn results_come_back_in_item_order_for_any_thread_count() {
        let items: Vec<u64> = (0..1000).collect();
        // Uneven work, so threads finish out of order.
        let slow = |&i: &u64| (0..(i % 7) * 1000).fold(i, |a, k| a.wrapping_mul(31).wrapping_add(k));
        let one = map_in_order(&items, 1, slow);
        for threads in [2, 3, 8, 2000] {
            assert_eq!(map_in_order(&items, threads, slow), one, "{threads} threads");
        }
        assert_eq!(one.len(), 1000);
        assert!(map_in_order(&[] as &[u64], 4, slow).is_empty());
    }
}
