//! Fixed-capacity ring of accepted samples, strictly increasing in time.

use glam::{DQuat, DVec3};

#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Stored {
    pub t_ns: u64,
    pub position: DVec3,
    pub orientation: DQuat,
}

const EMPTY: Stored = Stored {
    t_ns: 0,
    position: DVec3::ZERO,
    orientation: DQuat::IDENTITY,
};

/// Where a query time falls relative to the buffered samples.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Bracket {
    /// `t_q` equals a sample time.
    Exact(Stored),
    /// `a.t_ns < t_q < b.t_ns`.
    Between(Stored, Stored),
    /// `t_q` precedes the oldest sample.
    BeforeOldest(Stored),
    /// `t_q` follows the newest sample.
    AfterNewest(Stored),
}

#[derive(Debug, Clone)]
pub(crate) struct Ring<const N: usize> {
    buf: [Stored; N],
    head: usize,
    len: usize,
}

impl<const N: usize> Ring<N> {
    pub const fn new() -> Self {
        Ring {
            buf: [EMPTY; N],
            head: 0,
            len: 0,
        }
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn clear(&mut self) {
        self.head = 0;
        self.len = 0;
    }

    /// Logical index 0 is the oldest sample.
    fn get(&self, i: usize) -> Stored {
        self.buf[(self.head + i) % N]
    }

    /// Appends; the caller guarantees `s.t_ns` exceeds the newest time.
    /// When full the oldest sample is overwritten.
    pub fn push(&mut self, s: Stored) {
        if self.len < N {
            self.buf[(self.head + self.len) % N] = s;
            self.len += 1;
        } else {
            self.buf[self.head] = s;
            self.head = (self.head + 1) % N;
        }
    }

    /// `None` only when empty.
    pub fn bracket(&self, t_q: u64) -> Option<Bracket> {
        if self.len == 0 {
            return None;
        }
        let oldest = self.get(0);
        let newest = self.get(self.len - 1);
        if t_q < oldest.t_ns {
            return Some(Bracket::BeforeOldest(oldest));
        }
        if t_q > newest.t_ns {
            return Some(Bracket::AfterNewest(newest));
        }
        // First index with t ≥ t_q; exists because t_q ≤ newest.
        let (mut lo, mut hi) = (0, self.len - 1);
        while lo < hi {
            let mid = (lo + hi) / 2;
            if self.get(mid).t_ns < t_q {
                lo = mid + 1;
            } else {
                hi = mid;
            }
        }
        let b = self.get(lo);
        if b.t_ns == t_q {
            Some(Bracket::Exact(b))
        } else {
            // lo > 0 because t_q > oldest here.
            Some(Bracket::Between(self.get(lo - 1), b))
        }
    }
}
