// The halo exchange of a decomposed run on the device (Rust twins: the LocalBackend methods of
// backend::cpu::CpuSolver, with backend::halo::Route::destinations as the routing rule).
//
// After a step every particle the rank holds is routed: a ghost of the last step is dropped;
// an owned particle goes to its new owner (if that is another rank) and as a ghost to every
// other rank whose subdomain meets the cube of half-width `halo` around it, and stays here as
// owned, as a ghost, or not at all. route_count counts the records per partner (and the kept
// particles), the host lays the partners' messages out one after the other, route_pack writes
// them and marks the particles it drops (SPH_DROPPED) or turns into ghosts; unpack_records
// appends what arrived. Slots are taken per warp: a ballot per partner, one atomic per warp, the
// lanes' places by their rank in the ballot (a warp-wide prefix sum), so contention stays at one
// atomic per warp and partner.

#include "common.cuh"

// A record is SPH_RECORD_FLOATS floats: position, velocity, acceleration, the id bits, then with
// SPH_RECORD_DENSITY the density (generated per scene, Group::Records). Rust twin:
// backend::halo::RecordLayout.
// A rank that is not a partner. Rust twin: backend::halo::NO_SLOT.
#define SPH_NO_SLOT 0xffffffffu
// What a particle becomes here. Rust twin: backend::halo::Keep.
#define SPH_KEEP_OWNED 0u
#define SPH_KEEP_GHOST 1u
#define SPH_KEEP_DROP 2u

struct Destinations {
    unsigned int keep;
    unsigned int owner;        // partner index of the new owner, or SPH_NO_SLOT
    unsigned long long ghosts;  // bit k: a ghost copy for partner k
};

// Rust twin: backend::halo::layout_coordinate
SPH_DEVICE double layout_coordinate(float c) { return isfinite(c) ? (double)c : -__longlong_as_double(0x7ff0000000000000ll); }

// The cuts at or below x. Rust twin: backend::halo::axis_index
SPH_DEVICE unsigned int axis_index(const double* __restrict__ cuts, unsigned int count, double x) {
    unsigned int lo = 0u;
    unsigned int hi = count;
    while (lo < hi) {
        const unsigned int mid = (lo + hi) >> 1;
        if (cuts[mid] <= x) {
            lo = mid + 1u;
        } else {
            hi = mid;
        }
    }
    return lo;
}

// Rust twin: backend::halo::Route::destinations
SPH_DEVICE Destinations route_particle(float3 x, const RouteParams& r, const double* __restrict__ cuts,
                                       const unsigned int* __restrict__ slot) {
    const double c[3] = {layout_coordinate(x.x), layout_coordinate(x.y), layout_coordinate(x.z)};
    unsigned int lo[3], hi[3], own[3];
    unsigned int first = 0u;
    for (int a = 0; a < 3; ++a) {
        const double* axis_cuts = cuts + first;
        own[a] = axis_index(axis_cuts, r.cut_count[a], c[a]);
        lo[a] = axis_index(axis_cuts, r.cut_count[a], c[a] - r.halo);
        hi[a] = axis_index(axis_cuts, r.cut_count[a], c[a] + r.halo);
        first += r.cut_count[a];
    }
    const unsigned int owner = own[0] + r.ranks[0] * (own[1] + r.ranks[1] * own[2]);
    Destinations d = {SPH_KEEP_DROP, SPH_NO_SLOT, 0ull};
    for (unsigned int k = lo[2]; k <= hi[2]; ++k) {
        for (unsigned int j = lo[1]; j <= hi[1]; ++j) {
            for (unsigned int i = lo[0]; i <= hi[0]; ++i) {
                const unsigned int rank = i + r.ranks[0] * (j + r.ranks[1] * k);
                if (rank == r.me) {
                    d.keep = SPH_KEEP_GHOST;
                } else if (rank == owner) {
                    d.owner = slot[rank];
                } else if (slot[rank] != SPH_NO_SLOT) {
                    d.ghosts |= 1ull << slot[rank];
                }
            }
        }
    }
    if (d.owner == SPH_NO_SLOT) {
        d.keep = SPH_KEEP_OWNED;
    }
    return d;
}

// Every partner's bit of a particle's records.
SPH_DEVICE unsigned long long record_mask(const Destinations& d) {
    return d.ghosts | (d.owner != SPH_NO_SLOT ? 1ull << d.owner : 0ull);
}

SPH_DEVICE unsigned long long warp_or(unsigned long long v) {
    const unsigned int lo = __reduce_or_sync(0xffffffffu, (unsigned int)v);
    const unsigned int hi = __reduce_or_sync(0xffffffffu, (unsigned int)(v >> 32));
    return ((unsigned long long)hi << 32) | lo;
}

// The destinations of particle i at x4: none for a ghost of the last step, nor past the end
// (every lane of the warp calls it, so that the ballots below see the whole warp).
SPH_DEVICE Destinations destinations_at(unsigned int i, float4 x4, const RouteParams& r, const double* __restrict__ cuts,
                                        const unsigned int* __restrict__ slot) {
    if (i >= r.n || is_ghost(x4)) {
        const Destinations none = {SPH_KEEP_DROP, SPH_NO_SLOT, 0ull};
        return none;
    }
    return route_particle(xyz(x4), r, cuts, slot);
}

// Calls f(k, ballot) for every partner k that some lane of the warp has a record for, with the
// ballot of the lanes that have one.
template <typename F>
SPH_DEVICE void for_each_partner_ballot(const Destinations& d, F&& f) {
    const unsigned long long mask = record_mask(d);
    unsigned long long any = warp_or(mask);
    while (any != 0ull) {
        const unsigned int k = __ffsll((long long)any) - 1;
        any &= any - 1ull;
        f(k, __ballot_sync(0xffffffffu, (mask >> k) & 1ull));
    }
}

// counts[k]: records for partner k; counts[partners]: particles kept; counts[partners + 1]: kept
// as owned. Every lane of a warp takes part in the ballots, also past the end.
// Rust twin: the destinations and counts of backend::cpu::CpuSolver::route.
extern "C" __global__ void route_count(const RouteParams r, const RouteCountArgs args) {
    SPH_BIND(RouteCountArgs, args);
    const unsigned int i = blockIdx.x * blockDim.x + threadIdx.x;
    const unsigned int lane = threadIdx.x & 31u;
    const Destinations d = destinations_at(i, i < r.n ? pos[i] : make_float4(0.0f, 0.0f, 0.0f, 0.0f), r, cuts, slot);
    for_each_partner_ballot(d, [&](unsigned int k, unsigned int ballot) {
        if (lane == 0u) {
            atomicAdd(&counts[k], (unsigned int)__popc(ballot));
        }
    });
    const unsigned int kept = __ballot_sync(0xffffffffu, d.keep != SPH_KEEP_DROP);
    const unsigned int owned = __ballot_sync(0xffffffffu, d.keep == SPH_KEEP_OWNED);
    if (lane == 0u) {
        atomicAdd(&counts[r.partners], (unsigned int)__popc(kept));
        atomicAdd(&counts[r.partners + 1u], (unsigned int)__popc(owned));
    }
}

// Writes every record at offsets[k] + its place among partner k's (fill[k] counts them, zero at
// the start), then marks the particle: dropped, or a ghost here.
// Rust twin: the outbox and retain of backend::cpu::CpuSolver::route.
extern "C" __global__ void route_pack(const RouteParams r, const RoutePackArgs args) {
    SPH_BIND(RoutePackArgs, args);
    const unsigned int i = blockIdx.x * blockDim.x + threadIdx.x;
    const unsigned int lane = threadIdx.x & 31u;
    const float4 x4 = i < r.n ? pos[i] : make_float4(0.0f, 0.0f, 0.0f, 0.0f);
    const Destinations d = destinations_at(i, x4, r, cuts, slot);
    for_each_partner_ballot(d, [&](unsigned int k, unsigned int ballot) {
        const unsigned int leader = __ffs(ballot) - 1;
        unsigned int base = 0u;
        if (lane == leader) {
            base = atomicAdd(&fill[k], (unsigned int)__popc(ballot));
        }
        base = __shfl_sync(0xffffffffu, base, leader);
        if ((ballot >> lane) & 1u) {
            const unsigned int place = offsets[k] + base + __popc(ballot & ((1u << lane) - 1u));
            const float3 v = vel[i];
            const float3 a = acc[i];
            const unsigned int id = particle_id(x4) | (k == d.owner ? 0u : SPH_GHOST_BIT);
            float* out = outbox + (unsigned long long)place * SPH_RECORD_FLOATS;
            out[0] = x4.x;
            out[1] = x4.y;
            out[2] = x4.z;
            out[3] = v.x;
            out[4] = v.y;
            out[5] = v.z;
            out[6] = a.x;
            out[7] = a.y;
            out[8] = a.z;
            out[9] = __uint_as_float(id);
#if SPH_RECORD_DENSITY
            out[10] = rho[i];
#endif
        }
    });
    if (i < r.n) {
        if (d.keep == SPH_KEEP_DROP) {
            pos[i].w = __uint_as_float(SPH_DROPPED);
        } else if (d.keep == SPH_KEEP_GHOST) {
            pos[i].w = __uint_as_float(particle_id(x4) | SPH_GHOST_BIT);
        }
    }
}

// Appends `count` records after the first `n` particles (their densities with
// SPH_RECORD_DENSITY). Rust twin: backend::cpu::CpuSolver::unpack (FluidState::append).
extern "C" __global__ void unpack_records(const UnpackRecordsArgs args) {
    SPH_BIND(UnpackRecordsArgs, args);
    const unsigned int i = blockIdx.x * blockDim.x + threadIdx.x;
    if (i >= count) {
        return;
    }
    const float* in = inbox + (unsigned long long)i * SPH_RECORD_FLOATS;
    pos[n + i] = make_float4(in[0], in[1], in[2], in[9]);
    vel[n + i] = make_float3(in[3], in[4], in[5]);
    acc[n + i] = make_float3(in[6], in[7], in[8]);
#if SPH_RECORD_DENSITY
    rho[n + i] = in[10];
#endif
}

// keys[0]: ordered key of the largest finite coordinate along `axis` of the owned particles;
// keys[1]: of the largest negated one (both start at the key of -infinity).
// Rust twin: backend::cpu::CpuSolver::extent
extern "C" __global__ void axis_extent(const AxisExtentArgs args) {
    SPH_BIND(AxisExtentArgs, args);
    unsigned int hi = ordered_key(-__int_as_float(0x7f800000));
    unsigned int neg_lo = hi;
    for (unsigned int i = blockIdx.x * blockDim.x + threadIdx.x; i < n; i += gridDim.x * blockDim.x) {
        const float4 x4 = pos[i];
        const float c = axis == 0 ? x4.x : (axis == 1 ? x4.y : x4.z);
        if (is_ghost(x4) || !isfinite(c)) {
            continue;
        }
        hi = max(hi, ordered_key(c));
        neg_lo = max(neg_lo, ordered_key(-c));
    }
    hi = warp_max(hi);
    neg_lo = warp_max(neg_lo);
    if ((threadIdx.x & 31u) == 0u) {
        atomicMax(&keys[0], hi);
        atomicMax(&keys[1], neg_lo);
    }
}

// Owned particles per bin of `bins` bins over [lo, lo + bins / scale] along `axis`, ends clamped.
// Rust twin: backend::cpu::CpuSolver::histogram
extern "C" __global__ void axis_histogram(const AxisHistogramArgs args) {
    SPH_BIND(AxisHistogramArgs, args);
    for (unsigned int i = blockIdx.x * blockDim.x + threadIdx.x; i < n; i += gridDim.x * blockDim.x) {
        const float4 x4 = pos[i];
        const float c = axis == 0 ? x4.x : (axis == 1 ? x4.y : x4.z);
        if (is_ghost(x4) || !isfinite(c)) {
            continue;
        }
        const double t = ((double)c - lo) * scale;
        const unsigned int b = t <= 0.0 ? 0u : (t >= (double)bins ? bins - 1u : min((unsigned int)t, bins - 1u));
        atomicAdd(&counts[b], 1u);
    }
}
