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
    map_in_order_with(items, threads, || (), |_, item| f(item))
}

/// [`map_in_order`] where each thread first builds a state with `init` and hands it to
/// every call it makes: buffers reused from one item to the next (a network compiled
/// into the same allocation, genome after genome). `f` must not let what the state held
/// before change its result, or results would depend on which thread ran what.
pub fn map_in_order_with<T: Sync, S, R: Send>(
    items: &[T],
    threads: usize,
    init: impl Fn() -> S + Sync,
    f: impl Fn(&mut S, &T) -> R + Sync,
) -> Vec<R> {
    let threads = threads.clamp(1, items.len().max(1));
    if threads == 1 {
        let mut state = init();
        return items.iter().map(|item| f(&mut state, item)).collect();
    }
    let next = AtomicUsize::new(0);
    let mut done: Vec<(usize, R)> = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..threads)
            .map(|_| {
                scope.spawn(|| {
                    let mut state = init();
                    let mut out = Vec::new();
                    loop {
                        let i = next.fetch_add(1, Ordering::Relaxed);
                        let Some(item) = items.get(i) else { break };
                        out.push((i, f(&mut state, item)));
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
    use super::{map_in_order, map_in_order_with};
    use std::sync::atomic::{AtomicUsize, Ordering};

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

    #[test]
    fn each_thread_builds_one_state_and_keeps_it() {
        let items: Vec<u64> = (0..500).collect();
        let built = AtomicUsize::new(0);
        for threads in [1, 2, 4] {
            built.store(0, Ordering::Relaxed);
            // The state counts the items its thread has seen.
            let seen = map_in_order_with(
                &items,
                threads,
                || {
                    built.fetch_add(1, Ordering::Relaxed);
                    0u64
                },
                |count, &i| {
                    *count += 1;
                    (i * 2, *count)
                },
            );
            assert_eq!(built.load(Ordering::Relaxed), threads, "one state per thread");
            assert_eq!(seen.iter().map(|&(v, _)| v).collect::<Vec<_>>(), map_in_order(&items, 1, |&i| i * 2));
            // A state rebuilt per item would give every item the count 1.
            let first_items = seen.iter().filter(|&&(_, c)| c == 1).count();
            assert!((1..=threads).contains(&first_items), "{first_items} items saw a fresh state");
            if threads == 1 {
                assert!(seen.iter().map(|&(_, c)| c).eq(1..=500), "one state kept for the whole run");
            }
        }
    }
}
