//! Ranks as threads of one process, with a channel between every pair: the decomposition
//! without MPI (tests run every rank count and decomposition in-process with it).
//!
//! Every rank performs the same sequence of collective and partner operations, and a channel
//! keeps its messages in order, so matching by order is exact; sends never block.

use std::sync::mpsc::{channel, Receiver, Sender};

use super::{host_name, Communicator, Placement};

/// One rank of an in-process run.
pub struct ThreadRank {
    rank: usize,
    to: Vec<Sender<Vec<u8>>>,
    from: Vec<Receiver<Vec<u8>>>,
}

/// Runs `f` on `size` ranks, one thread each; returns their results in rank order.
pub fn run<T: Send>(size: usize, f: impl Fn(&ThreadRank) -> T + Sync) -> Vec<T> {
    let mut to: Vec<Vec<Sender<Vec<u8>>>> = (0..size).map(|_| Vec::with_capacity(size)).collect();
    let mut from: Vec<Vec<Receiver<Vec<u8>>>> = (0..size).map(|_| Vec::with_capacity(size)).collect();
    for sender in to.iter_mut() {
        for receiver in from.iter_mut() {
            let (s, r) = channel();
            sender.push(s);
            receiver.push(r);
        }
    }
    let ranks: Vec<ThreadRank> =
        to.into_iter().zip(from).enumerate().map(|(rank, (to, from))| ThreadRank { rank, to, from }).collect();
    std::thread::scope(|scope| {
        let f = &f;
        let handles: Vec<_> = ranks.into_iter().map(|r| scope.spawn(move || f(&r))).collect();
        handles.into_iter().map(|h| h.join().unwrap_or_else(|e| std::panic::resume_unwind(e))).collect()
    })
}

impl ThreadRank {
    fn send(&self, rank: usize, bytes: Vec<u8>) {
        self.to[rank].send(bytes).expect("a rank thread ended early");
    }

    fn receive(&self, rank: usize) -> Vec<u8> {
        self.from[rank].recv().expect("a rank thread ended early")
    }
}

impl Communicator for ThreadRank {
    fn rank(&self) -> usize {
        self.rank
    }

    fn size(&self) -> usize {
        self.to.len()
    }

    fn placement(&self) -> Placement {
        Placement { host: host_name(), node_rank: self.rank, node_size: self.size() }
    }

    fn all_gather(&self, mine: &[f64]) -> Vec<f64> {
        self.all_gather_bytes(bytemuck::cast_slice(mine))
            .iter()
            .flat_map(|b| bytemuck::pod_collect_to_vec::<u8, f64>(b))
            .collect()
    }

    fn sum(&self, values: &mut [f64]) {
        let all = self.all_gather(values);
        let len = values.len().max(1);
        for (k, v) in values.iter_mut().enumerate() {
            *v = all.iter().skip(k).step_by(len).sum();
        }
    }

    fn gather_bytes(&self, mine: &[u8]) -> Option<Vec<Vec<u8>>> {
        if self.rank != 0 {
            self.send(0, mine.to_vec());
            return None;
        }
        Some((0..self.size()).map(|r| if r == 0 { mine.to_vec() } else { self.receive(r) }).collect())
    }

    fn all_gather_bytes(&self, mine: &[u8]) -> Vec<Vec<u8>> {
        for r in (0..self.size()).filter(|&r| r != self.rank) {
            self.send(r, mine.to_vec());
        }
        (0..self.size()).map(|r| if r == self.rank { mine.to_vec() } else { self.receive(r) }).collect()
    }

    fn exchange_counts(&self, partners: &[usize], mine: &[u64]) -> Vec<u64> {
        for (&p, count) in partners.iter().zip(mine) {
            self.send(p, count.to_le_bytes().to_vec());
        }
        partners.iter().map(|&p| u64::from_le_bytes(self.receive(p).try_into().expect("a count is 8 bytes"))).collect()
    }

    fn exchange_into(&self, partners: &[usize], outgoing: &[&[u8]], incoming: &mut [&mut [u8]]) {
        for (&p, bytes) in partners.iter().zip(outgoing) {
            self.send(p, bytes.to_vec());
        }
        for (&p, into) in partners.iter().zip(incoming.iter_mut()) {
            let bytes = self.receive(p);
            assert_eq!(bytes.len(), into.len(), "rank {p} sent another size than it announced");
            into.copy_from_slice(&bytes);
        }
    }
}
