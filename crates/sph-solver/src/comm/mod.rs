//! The communicator seam: what the decomposition needs from MPI, and nothing more.
//!
//! `Single` is the one-rank communicator of the default build; `mpi::World` (feature `mpi`)
//! wraps rsmpi; `threads` runs ranks as threads of one process. Every other module is MPI-free and talks to `dyn Communicator`.

#[cfg(feature = "mpi")]
pub mod mpi;
pub mod threads;

/// Where a rank runs.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Placement {
    pub host: String,
    /// Rank among the ranks of this host (shared-memory split), and their count.
    pub node_rank: usize,
    pub node_size: usize,
}

/// The collective and point-to-point operations of a decomposed run.
pub trait Communicator {
    fn rank(&self) -> usize;
    fn size(&self) -> usize;
    fn placement(&self) -> Placement;
    /// Every rank's `mine` (the same length on every rank), concatenated in rank order.
    fn all_gather(&self, mine: &[f64]) -> Vec<f64>;
    /// Element-wise sum over ranks, in place.
    fn sum(&self, values: &mut [f64]);
    /// Whether `ok` holds on every rank (one collective; none on one rank): how ranks agree on
    /// the outcome of a write, so that none goes on alone into the next collective.
    fn all_ok(&self, ok: bool) -> bool {
        if self.size() == 1 {
            return ok;
        }
        let mut failed = [if ok { 0.0 } else { 1.0 }];
        self.sum(&mut failed);
        failed[0] == 0.0
    }
    /// Every rank's bytes on rank 0 (in rank order); `None` on the other ranks.
    fn gather_bytes(&self, mine: &[u8]) -> Option<Vec<Vec<u8>>>;
    /// Every rank's bytes on every rank (in rank order).
    fn all_gather_bytes(&self, mine: &[u8]) -> Vec<Vec<u8>>;
    /// Non-blocking exchange of one number with each of `partners` (message sizes): sends
    /// `mine[k]` to `partners[k]` and returns what each partner sent, in the same order. The
    /// relation must be symmetric (a partner of mine lists me), which the decomposition
    /// guarantees; no rank order is imposed (no deadlock).
    fn exchange_counts(&self, partners: &[usize], mine: &[u64]) -> Vec<u64>;
    /// Non-blocking exchange of data with `partners`: sends `outgoing[k]` to `partners[k]` and
    /// receives into `incoming[k]`, whose lengths are what the partners send (known from
    /// `exchange_counts`; empty messages are fine).
    fn exchange_into(&self, partners: &[usize], outgoing: &[&[u8]], incoming: &mut [&mut [u8]]);
}

/// The communicator of a run without MPI: one rank.
#[derive(Debug, Default, Clone, Copy)]
pub struct Single;

impl Communicator for Single {
    fn rank(&self) -> usize {
        0
    }

    fn size(&self) -> usize {
        1
    }

    fn placement(&self) -> Placement {
        Placement { host: host_name(), node_rank: 0, node_size: 1 }
    }

    fn all_gather(&self, mine: &[f64]) -> Vec<f64> {
        mine.to_vec()
    }

    fn sum(&self, _values: &mut [f64]) {}

    fn gather_bytes(&self, mine: &[u8]) -> Option<Vec<Vec<u8>>> {
        Some(vec![mine.to_vec()])
    }

    fn all_gather_bytes(&self, mine: &[u8]) -> Vec<Vec<u8>> {
        vec![mine.to_vec()]
    }

    fn exchange_counts(&self, partners: &[usize], _mine: &[u64]) -> Vec<u64> {
        assert!(partners.is_empty(), "a single rank has no partners");
        Vec::new()
    }

    fn exchange_into(&self, partners: &[usize], _outgoing: &[&[u8]], _incoming: &mut [&mut [u8]]) {
        assert!(partners.is_empty(), "a single rank has no partners");
    }
}

/// This machine's host name (for the run log).
pub fn host_name() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|s| s.trim().to_string())
        .ok()
        .filter(|s| !s.is_empty())
        .or_else(|| std::env::var("HOSTNAME").ok())
        .unwrap_or_else(|| "localhost".to_string())
}
