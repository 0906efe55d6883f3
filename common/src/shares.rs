//! Work cut into contiguous shares over threads, the results back in order (the in-process
//! run's `--threads`, `docs/latency.md` "Every core in-process"). The caller keeps the bits
//! the same on any number of threads by combining the results in that order.

use std::ops::Range;

/// `0..n` cut into at most `threads` contiguous ranges of about equal length (none empty).
pub fn equal_ranges(n: usize, threads: usize) -> Vec<Range<usize>> {
    let share = n.div_ceil(threads.max(1)).max(1);
    (0..n)
        .step_by(share)
        .map(|lo| lo..(lo + share).min(n))
        .collect()
}

/// `f` of each range, the first on this thread and the others each on a thread of its own,
/// the results in the ranges' order.
pub fn on_ranges<R: Send>(ranges: &[Range<usize>], f: impl Fn(Range<usize>) -> R + Sync) -> Vec<R> {
    let Some((first, rest)) = ranges.split_first() else {
        return Vec::new();
    };
    let f = &f;
    std::thread::scope(|s| {
        let others: Vec<_> = rest
            .iter()
            .map(|r| {
                let r = r.clone();
                s.spawn(move || f(r))
            })
            .collect();
        let mut all = vec![f(first.clone())];
        all.extend(
            others
                .into_iter()
                .map(|h| h.join().expect("a share panicked")),
        );
        all
    })
}

/// [`on_ranges`] over `items` cut by [`equal_ranges`], each share handed mutably with the
/// index of its first item.
pub fn on_shares_mut<T: Send, R: Send>(
    items: &mut [T],
    threads: usize,
    f: impl Fn(usize, &mut [T]) -> R + Sync,
) -> Vec<R> {
    let share = items.len().div_ceil(threads.max(1)).max(1);
    let f = &f;
    let mut parts = items.chunks_mut(share).enumerate();
    let Some((_, first)) = parts.next() else {
        return Vec::new();
    };
    std::thread::scope(|s| {
        let others: Vec<_> = parts
            .map(|(k, part)| s.spawn(move || f(k * share, part)))
            .collect();
        let mut all = vec![f(0, first)];
        all.extend(
            others
                .into_iter()
                .map(|h| h.join().expect("a share panicked")),
        );
        all
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shares_cover_every_item_once_in_order() {
        assert_eq!(equal_ranges(10, 3), vec![0..4, 4..8, 8..10]);
        assert_eq!(equal_ranges(2, 8), vec![0..1, 1..2]);
        assert!(equal_ranges(0, 2).is_empty());
        let sums = on_ranges(&equal_ranges(100, 3), |r| r.sum::<usize>());
        assert_eq!(sums.iter().sum::<usize>(), 4950);
        let mut v: Vec<usize> = vec![0; 10];
        let firsts = on_shares_mut(&mut v, 3, |first, part| {
            for (k, x) in part.iter_mut().enumerate() {
                *x = first + k;
            }
            first
        });
        assert_eq!(firsts, vec![0, 4, 8]);
        assert_eq!(v, (0..10).collect::<Vec<_>>());
    }
}
