//! Sequence gaps of a robot's current boot, for the operator's counters only: what is stored and
//! what reports sum is decided by the database (the rows an insert actually stored), never here.
//!
//! Bounded whatever a peer sends: holes are kept as ranges, at most [`MAX_RANGES`] of them, so a
//! robot that jumps a million sequence numbers ahead opens one range, not a million entries; only
//! the newest boot of a robot is tracked, so a boot's memory is released when the next one starts.

use std::collections::BTreeMap;

/// Most hole ranges remembered per boot; past that the oldest are forgotten (still counted as
/// detected, no longer as open).
pub const MAX_RANGES: usize = 256;

/// The holes below the highest sequence number stored for one boot.
#[derive(Debug, Default, Clone, PartialEq)]
pub struct Gaps {
    max: Option<u64>,
    /// start -> end (exclusive) of each missing range.
    missing: BTreeMap<u64, u64>,
}

/// What one stored sequence number changed.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct GapChange {
    pub opened: u64,
    pub closed: u64,
    /// Missing numbers no longer tracked (the range limit).
    pub forgotten: u64,
}

impl Gaps {
    /// Starts from the highest sequence number already stored (holes below it are unknown).
    pub fn starting_at(max: Option<u64>) -> Self {
        Gaps { max, missing: BTreeMap::new() }
    }

    /// Missing numbers tracked.
    pub fn open(&self) -> u64 {
        // Saturating: two holes of 2^63 each must not wrap to a small count.
        self.missing.iter().fold(0u64, |open, (s, e)| open.saturating_add(e - s))
    }

    /// Records that `seq` was stored.
    pub fn stored(&mut self, seq: u64) -> GapChange {
        let mut change = GapChange::default();
        match self.max {
            None => self.max = Some(seq),
            Some(max) if seq > max => {
                if seq > max + 1 {
                    change.opened = seq - max - 1;
                    self.missing.insert(max + 1, seq);
                }
                self.max = Some(seq);
            }
            Some(_) => {
                if let Some((&start, &end)) = self.missing.range(..=seq).next_back()
                    && seq < end
                {
                    self.missing.remove(&start);
                    if start < seq {
                        self.missing.insert(start, seq);
                    }
                    if seq + 1 < end {
                        self.missing.insert(seq + 1, end);
                    }
                    change.closed = 1;
                }
            }
        }
        while self.missing.len() > MAX_RANGES {
            if let Some((start, end)) = self.missing.pop_first() {
                change.forgotten = change.forgotten.saturating_add(end - start);
            }
        }
        change
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// (stored sequence numbers in order, open after, opened in total, closed in total)
    #[test]
    fn ranges_open_and_close() {
        let cases: &[(&[u64], u64, u64, u64)] = &[
            (&[0, 1, 2], 0, 0, 0),
            (&[0, 3], 2, 2, 0),
            (&[0, 3, 1, 2], 0, 2, 2),
            (&[10, 5, 3, 11, 2], 0, 0, 0), // below the first seen: unknown, not a hole
            (&[0, 5, 3], 3, 4, 1),
            (&[0, 1_000_001], 1_000_000, 1_000_000, 0),
            (&[0, 1_000_001, 500_000], 999_999, 1_000_000, 1),
            (&[0, 2, 2], 1, 1, 0),
        ];
        for (seqs, open, opened, closed) in cases {
            let mut g = Gaps::default();
            let (mut o, mut c) = (0, 0);
            for s in *seqs {
                let ch = g.stored(*s);
                o += ch.opened;
                c += ch.closed;
            }
            assert_eq!((g.open(), o, c), (*open, *opened, *closed), "{seqs:?}");
        }
    }

    #[test]
    fn ranges_are_bounded() {
        let mut g = Gaps::default();
        let mut forgotten = 0;
        for i in 0..10_000u64 {
            forgotten += g.stored(i * 2).forgotten;
        }
        assert_eq!(g.missing.len(), MAX_RANGES);
        assert_eq!(g.open() + forgotten, 9_999);
    }
}
