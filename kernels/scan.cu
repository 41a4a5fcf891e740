// Exclusive prefix sum of the cell counters, in place: counts become cell starts (Rust twin: the
// `starts` of neighbour::BlockList::rebuild, over all cells of the table rather than the
// non-empty blocks). Reduce-then-scan over tiles of SPH_SCAN_TILE counters: scan_tiles scans each
// tile and writes its total; the totals are scanned the same way (backend::cuda::solver::Scan
// drives the levels); scan_add adds each tile's offset.

#include "common.cuh"

#define SPH_SCAN_ITEMS 8
#define SPH_SCAN_TILE (SPH_BLOCK * SPH_SCAN_ITEMS)

// Rust twin: backend::cuda::solver::Scan::run (one level, first half).
extern "C" __global__ void scan_tiles(const ScanTilesArgs args) {
    SPH_BIND(ScanTilesArgs, args);
    __shared__ unsigned int warp_totals[SPH_BLOCK / 32];
    const unsigned int base = blockIdx.x * SPH_SCAN_TILE + threadIdx.x * SPH_SCAN_ITEMS;
    unsigned int v[SPH_SCAN_ITEMS];
    unsigned int total = 0;
#pragma unroll
    for (int k = 0; k < SPH_SCAN_ITEMS; ++k) {
        const unsigned int idx = base + k;
        const unsigned int x = idx < len ? data[idx] : 0u;
        v[k] = total;
        total += x;
    }
    const unsigned int lane = threadIdx.x & 31u;
    const unsigned int warp = threadIdx.x >> 5;
    unsigned int inclusive = total;
    for (int o = 1; o < 32; o <<= 1) {
        const unsigned int y = __shfl_up_sync(0xffffffffu, inclusive, o);
        if (lane >= (unsigned int)o) {
            inclusive += y;
        }
    }
    if (lane == 31u) {
        warp_totals[warp] = inclusive;
    }
    __syncthreads();
    if (warp == 0) {
        const unsigned int w = lane < SPH_BLOCK / 32 ? warp_totals[lane] : 0u;
        unsigned int wi = w;
        for (int o = 1; o < 32; o <<= 1) {
            const unsigned int y = __shfl_up_sync(0xffffffffu, wi, o);
            if (lane >= (unsigned int)o) {
                wi += y;
            }
        }
        if (lane < SPH_BLOCK / 32) {
            warp_totals[lane] = wi - w;
        }
        if (lane == SPH_BLOCK / 32 - 1) {
            tile_sums[blockIdx.x] = wi;
        }
    }
    __syncthreads();
    const unsigned int offset = warp_totals[warp] + inclusive - total;
#pragma unroll
    for (int k = 0; k < SPH_SCAN_ITEMS; ++k) {
        const unsigned int idx = base + k;
        if (idx < len) {
            data[idx] = v[k] + offset;
        }
    }
}

// Rust twin: backend::cuda::solver::Scan::run (one level, second half).
extern "C" __global__ void scan_add(const ScanAddArgs args) {
    SPH_BIND(ScanAddArgs, args);
    const unsigned int add = tile_offsets[blockIdx.x];
    const unsigned int base = blockIdx.x * SPH_SCAN_TILE + threadIdx.x;
#pragma unroll
    for (int k = 0; k < SPH_SCAN_ITEMS; ++k) {
        const unsigned int idx = base + k * SPH_BLOCK;
        if (idx < len) {
            data[idx] += add;
        }
    }
}
