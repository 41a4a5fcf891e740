//! How the routed records of a step travel between partner ranks: the seam between the
//! decomposition and the hardware path. `HostStaging` sends them through the communicator from
//! host memory that the backend provides (plain memory on the CPU backend, pinned memory filled
//! by an asynchronous device copy on the CUDA backend). A device-to-device transport (NCCL
//! through cudarc, or CUDA-aware MPI) would implement the same trait over the backend's device
//! buffers and skip the two host copies; docs/decomposition.md says what it would gain.

use std::time::Instant;

use crate::backend::halo::Staging;
use crate::backend::{is_ghost, BackendError, LocalBackend};
use crate::comm::Communicator;

/// What one exchange moved.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Exchanged {
    /// Records received (now in the backend's inbox, in partner order).
    pub received: usize,
    /// Owned particles among them (migrants from the partners).
    pub arrivals: usize,
    /// Records this rank sent as owned particles to their new owners.
    pub departures: usize,
    pub bytes_sent: u64,
    /// Wall time of the message round \[s\].
    pub mpi: f64,
}

/// Moves the records a backend routed to the partner ranks, and theirs into it.
pub trait Transport {
    /// Sends `partners[k]` the `counts[k]` records of partner k from `local`'s outbox and
    /// receives theirs into its inbox. Every rank calls it every step, also with nothing to send
    /// (`counts` all 0): the partners wait for its messages.
    fn exchange(
        &mut self,
        comm: &dyn Communicator,
        partners: &[usize],
        counts: &[usize],
        local: &mut dyn LocalBackend,
    ) -> Result<Exchanged, BackendError>;
}

/// Records staged in host memory and sent through the communicator (sizes first, then data,
/// non-blocking, with every partner at once).
#[derive(Debug, Default)]
pub struct HostStaging;

/// Splits `records` (of `words` words each) into consecutive parts of `counts` records, as
/// bytes.
fn parts<'a>(records: &'a [u32], words: usize, counts: &[usize]) -> Vec<&'a [u8]> {
    let mut at = 0;
    counts
        .iter()
        .map(|&c| {
            let part = bytemuck::cast_slice(&records[at..at + c * words]);
            at += c * words;
            part
        })
        .collect()
}

impl Transport for HostStaging {
    fn exchange(
        &mut self,
        comm: &dyn Communicator,
        partners: &[usize],
        counts: &[usize],
        local: &mut dyn LocalBackend,
    ) -> Result<Exchanged, BackendError> {
        let start = Instant::now();
        let mine: Vec<u64> = counts.iter().map(|&c| c as u64).collect();
        let theirs: Vec<usize> = comm.exchange_counts(partners, &mine).into_iter().map(|c| c as usize).collect();
        let mut mpi = start.elapsed().as_secs_f64();
        let received = theirs.iter().sum();
        let Staging { layout, outbox, inbox } = local.staging(received)?;
        let sent: usize = counts.iter().sum();
        let outgoing = parts(outbox, layout.words(), counts);
        let start = Instant::now();
        {
            let mut incoming: Vec<&mut [u8]> = Vec::with_capacity(partners.len());
            let mut rest: &mut [u8] = bytemuck::cast_slice_mut(&mut inbox[..received * layout.words()]);
            for &c in &theirs {
                let (part, tail) = std::mem::take(&mut rest).split_at_mut(c * layout.bytes());
                incoming.push(part);
                rest = tail;
            }
            comm.exchange_into(partners, &outgoing, &mut incoming);
        }
        mpi += start.elapsed().as_secs_f64();
        let owned = |records: &[u32], n: usize| (0..n).filter(|&i| !is_ghost(layout.id(records, i))).count();
        Ok(Exchanged {
            received,
            arrivals: owned(inbox, received),
            departures: owned(outbox, sent),
            bytes_sent: (sent * layout.bytes()) as u64,
            mpi,
        })
    }
}
