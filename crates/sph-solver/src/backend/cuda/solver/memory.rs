//! The device memory of `CudaSolver`: every buffer allocated through one `Allocator`, which
//! records its name and size (`CudaSolver::memory`, bytes per particle) and turns an
//! out-of-memory refusal into `CudaError::OutOfMemory` with the numbers; the bytes a scene needs,
//! checked before anything is allocated.

use super::*;

/// Device memory of one buffer.
#[derive(Debug, Clone)]
pub struct Allocation {
    pub name: &'static str,
    pub bytes: usize,
}

/// Device allocations, with their sizes recorded and out-of-memory reported clearly.
pub(super) struct Allocator {
    pub(super) stream: Arc<CudaStream>,
    pub(super) list: Vec<Allocation>,
}

impl Allocator {
    pub(super) fn zeros<T: DeviceRepr + ValidAsZeroBits>(
        &mut self,
        name: &'static str,
        len: usize,
    ) -> Result<CudaSlice<T>, CudaError> {
        let bytes = len.max(1) * std::mem::size_of::<T>();
        let slice = self.stream.alloc_zeros::<T>(len.max(1)).map_err(|source| self.error(name, bytes, source))?;
        self.list.push(Allocation { name, bytes });
        Ok(slice)
    }

    pub(super) fn upload<T: DeviceRepr + ValidAsZeroBits>(
        &mut self,
        name: &'static str,
        data: &[T],
    ) -> Result<CudaSlice<T>, CudaError> {
        self.upload_with_capacity(name, data, data.len())
    }

    /// A buffer of `capacity` elements that starts with `data`.
    pub(super) fn upload_with_capacity<T: DeviceRepr + ValidAsZeroBits>(
        &mut self,
        name: &'static str,
        data: &[T],
        capacity: usize,
    ) -> Result<CudaSlice<T>, CudaError> {
        let mut slice = self.zeros(name, capacity.max(data.len()))?;
        if !data.is_empty() {
            let bytes = std::mem::size_of_val(data);
            self.stream
                .memcpy_htod(data, &mut slice.slice_mut(0..data.len()))
                .map_err(|source| self.error(name, bytes, source))?;
        }
        Ok(slice)
    }

    /// Forgets a temporary buffer (freed by its drop).
    pub(super) fn release(&mut self, name: &'static str) {
        if let Some(i) = self.list.iter().position(|a| a.name == name) {
            self.list.remove(i);
        }
    }

    pub(super) fn error(&self, name: &'static str, bytes: usize, source: DriverError) -> CudaError {
        if source.0 == sys::CUresult::CUDA_ERROR_OUT_OF_MEMORY {
            let (free, total) = crate::backend::cuda::free_memory(self.stream.context()).unwrap_or((0, 0));
            let allocated = self.list.iter().map(|a| a.bytes).sum();
            CudaError::OutOfMemory { what: name, bytes, allocated, free, total }
        } else {
            CudaError::Driver { what: format!("allocating {name} ({bytes} bytes)"), source }
        }
    }
}

/// What the device's free memory must exceed the solver's bytes by. The stream-ordered pool that
/// cudarc allocates from takes device memory in pieces larger than the buffers, so what
/// `cuMemGetInfo` reports free is not what the pool can still hand out. Measured on an H100
/// (reports/gpu-memory): buffers refused half way with 8 MiB, and with 16.6 MiB (25 MB reported
/// free at the refusal), more than the buffers' bytes free. With this reserve a scene that does
/// not fit is refused before anything is allocated; it is 0.08 % of an 80 GB card.
pub(super) const ALLOCATION_RESERVE: usize = 64 << 20;

/// Every device byte the solver allocates for n fluid and nb boundary particles (checked against
/// the free memory before allocating).
pub(super) fn required_bytes(n: usize, nb: usize, cell_mask: u32, boundary_cell_mask: u32) -> usize {
    let state = 16 + 12 + 12;
    2 * state * n + 8 * n + 4 * (cell_mask as usize + 2) + 16 * nb + 4 * (boundary_cell_mask as usize + 2) + 24 * nb
}
