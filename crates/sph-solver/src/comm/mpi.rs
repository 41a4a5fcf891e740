//! The MPI communicator (rsmpi over MPICH): the only module that calls MPI.

use mpi::collective::SystemOperation;
use mpi::datatype::PartitionMut;
use mpi::request::WaitGuard;
use mpi::topology::SimpleCommunicator;
use mpi::traits::Communicator as _;
use mpi::traits::*;

use super::{Communicator, Placement};

const TAG_SIZE: i32 = 1;
const TAG_DATA: i32 = 2;

/// `MPI_COMM_WORLD` with the shared-memory split of its host; MPI is finalised when it drops.
pub struct World {
    world: SimpleCommunicator,
    placement: Placement,
    _universe: mpi::environment::Universe,
}

impl World {
    /// Initialises MPI; `None` when it was initialised already.
    pub fn init() -> Option<Self> {
        let universe = mpi::initialize()?;
        let world = universe.world();
        let node = world.split_shared(world.rank());
        let host = mpi::environment::processor_name().unwrap_or_else(|_| super::host_name());
        let placement = Placement { host, node_rank: node.rank() as usize, node_size: node.size() as usize };
        Some(Self { world, placement, _universe: universe })
    }

    /// Counts and displacements (in elements) of a variable-count gather.
    fn partition(counts: &[i32]) -> Vec<i32> {
        counts
            .iter()
            .scan(0i32, |offset, &c| {
                let at = *offset;
                *offset += c;
                Some(at)
            })
            .collect()
    }

    fn split(buffer: &[u8], counts: &[i32]) -> Vec<Vec<u8>> {
        let mut at = 0usize;
        counts
            .iter()
            .map(|&c| {
                let part = buffer[at..at + c as usize].to_vec();
                at += c as usize;
                part
            })
            .collect()
    }
}

fn count(bytes: &[u8]) -> i32 {
    i32::try_from(bytes.len()).expect("an MPI message over 2 GiB: use more ranks")
}

impl Communicator for World {
    fn rank(&self) -> usize {
        self.world.rank() as usize
    }

    fn size(&self) -> usize {
        self.world.size() as usize
    }

    fn placement(&self) -> Placement {
        self.placement.clone()
    }

    fn all_gather(&self, mine: &[f64]) -> Vec<f64> {
        let mut all = vec![0.0f64; mine.len() * self.size()];
        self.world.all_gather_into(mine, &mut all[..]);
        all
    }

    fn sum(&self, values: &mut [f64]) {
        let mine = values.to_vec();
        self.world.all_reduce_into(&mine[..], values, SystemOperation::sum());
    }

    fn gather_bytes(&self, mine: &[u8]) -> Option<Vec<Vec<u8>>> {
        let root = self.world.process_at_rank(0);
        let n = count(mine);
        if self.world.rank() != 0 {
            root.gather_into(&n);
            root.gather_varcount_into(mine);
            return None;
        }
        let mut counts = vec![0i32; self.size()];
        root.gather_into_root(&n, &mut counts[..]);
        let displs = Self::partition(&counts);
        let mut buffer = vec![0u8; counts.iter().map(|&c| c as usize).sum()];
        {
            let mut part = PartitionMut::new(&mut buffer[..], &counts[..], &displs[..]);
            root.gather_varcount_into_root(mine, &mut part);
        }
        Some(Self::split(&buffer, &counts))
    }

    fn all_gather_bytes(&self, mine: &[u8]) -> Vec<Vec<u8>> {
        let mut counts = vec![0i32; self.size()];
        self.world.all_gather_into(&count(mine), &mut counts[..]);
        let displs = Self::partition(&counts);
        let mut buffer = vec![0u8; counts.iter().map(|&c| c as usize).sum()];
        {
            let mut part = PartitionMut::new(&mut buffer[..], &counts[..], &displs[..]);
            self.world.all_gather_varcount_into(mine, &mut part);
        }
        Self::split(&buffer, &counts)
    }

    fn exchange_counts(&self, partners: &[usize], mine: &[u64]) -> Vec<u64> {
        assert_eq!(partners.len(), mine.len(), "one count per partner");
        let mut incoming = vec![0u64; partners.len()];
        mpi::request::scope(|scope| {
            let mut pending = Vec::with_capacity(2 * partners.len());
            for (&p, count) in partners.iter().zip(incoming.iter_mut()) {
                let from = self.world.process_at_rank(p as i32);
                pending.push(WaitGuard::from(from.immediate_receive_into_with_tag(scope, count, TAG_SIZE)));
            }
            for (&p, count) in partners.iter().zip(mine) {
                let to = self.world.process_at_rank(p as i32);
                pending.push(WaitGuard::from(to.immediate_send_with_tag(scope, count, TAG_SIZE)));
            }
        });
        incoming
    }

    fn exchange_into(&self, partners: &[usize], outgoing: &[&[u8]], incoming: &mut [&mut [u8]]) {
        assert_eq!(partners.len(), outgoing.len(), "one message per partner");
        assert_eq!(partners.len(), incoming.len(), "one buffer per partner");
        // Each message must fit an MPI count (panics with the remedy otherwise).
        outgoing.iter().for_each(|b| _ = count(b));
        incoming.iter().for_each(|b| _ = count(b));
        mpi::request::scope(|scope| {
            let mut pending = Vec::with_capacity(2 * partners.len());
            for (&p, buffer) in partners.iter().zip(incoming.iter_mut()) {
                let from = self.world.process_at_rank(p as i32);
                pending.push(WaitGuard::from(from.immediate_receive_into_with_tag(scope, &mut buffer[..], TAG_DATA)));
            }
            for (&p, buffer) in partners.iter().zip(outgoing) {
                let to = self.world.process_at_rank(p as i32);
                pending.push(WaitGuard::from(to.immediate_send_with_tag(scope, &buffer[..], TAG_DATA)));
            }
        });
    }
}
