//! The FPIC hydrodynamic step (METHOD.md §2; Sultanov et al., FPIC3D, 2009), in 3D.
//!
//! Per step, with particles sorted by cell and each box inside one cell (after
//! `particles::split_merge::remap`):
//! 1. **Preliminary (Eulerian) step.** Mass and momentum go from particles to the grid nodes
//!    (cell corners) with the volume-overlap weights S_np = (1/V_p)∫_box N_n dV of the
//!    trilinear node functions N_n; for a box inside one cell this equals the trilinear
//!    weight of its centre (the paper's "bi/trilinear interpolation"), so velocities at
//!    nodes are mass-weighted. The pressure gradient is taken on the grid in the weak
//!    (finite-element) form: the node force F_n = Σ_p V_p (p + q)_p ∇S_np − V_p s_p·∇S_np,
//!    i.e. the volume-weighted stress of the particles differenced over the node's cells.
//!    New node velocities u_n^{n+1} = u_n + Δt F_n / M_n (see "Free surfaces" for nearly
//!    massless nodes); the accelerations go back to particles with the transposed weights
//!    S_np, which makes momentum exchange exact: Σ_p m_p Δu_p = Δt Σ_n F_n = 0 inside the
//!    domain. Artificial viscosity q = Q_l ρ c |∇·u| Δx + Q_q² ρ (∇·u)² Δx²
//!    acts only in compression.
//! 2. **Main (Lagrangian) step.** x += Δt u^{n+1} (grid velocity at the centre), box sizes
//!    follow the strain rate (h_a *= 1 + Δt ∂u_a/∂x_a, rescaled so that the volume follows
//!    the density), ρ^{n+1} = ρ^n / (1 + Δt ∇·u^{n+1}), and the specific *total* energy
//!    (paper) gains Δt [σ:L̄ / ρ + Σ_n S_np F_n·ū_n / M_n] with ū = (u^n + u^{n+1})/2 at the
//!    nodes: the first term is the particle's stress work, the second its share of the
//!    kinetic power of the nodes; summed over particles they cancel exactly, so total energy
//!    is conserved to round-off (walls do no work, free faces carry zero traction).
//! 3. **Split and merge** (`particles::split_merge`), then the EOS gives p, c, T.
//!
//! **Free surfaces (nearly massless nodes).** A box that grows past a cell face at a free
//! surface is split there; the sliver child of width ε·Δx in the empty outer cell has its
//! centre ε/2 from the face, so its outer nodes get mass ∝ ε² but force ∝ ε, and F/M ∝ 1/ε
//! (the small-mass problem of MPM). Such nodes also arise from partial-volume particles of
//! bodies whose faces are not on cell faces. Treatment (chosen to leave every node touched
//! by a full cell of matter exactly as before, and to keep mass, momentum and total energy
//! exact everywhere):
//! - a node is *floored* when its volume V_n = Σ_p S_np V_p is below f·V_cell/8
//!   (`HydroParams::node_volume_floor` f, default 0.25; a full cube particle gives every
//!   corner ≥ V_cell/8, so interior, wall and domain-corner nodes are never floored);
//! - particles are accelerated with the true lumped mass, Δu_p = Δt Σ_n S_np F_n/M_n: the
//!   per-particle acceleration stays bounded (S_np/M_n ≤ 1/m_p) and momentum is exact;
//! - the node velocity u^{n+1} at a floored node is the mass-weighted mean of the updated
//!   particle velocities (the MUSL form of MPM), not u^n + Δt F/M: it is bounded, and the
//!   strain rate follows the *new* velocities (a lagged velocity, e.g. a plain mass floor,
//!   is forward-Euler on the sliver's elastic mode and grows, measured with strength);
//! - the energy identity holds for any node velocity field ū (stress work and kinetic
//!   power use the same ū), so total energy stays exact.
//! The wall test uses the kinematic mass M' = M max(1, f V_cell/(8 V_n)). Measured
//! (tests/hydro_free_surface.rs): hot W/C/Al blocks releasing into vacuum, aligned or not
//! with the cells, with or without the elastic deviator, conserve energy to ~1e-15 and
//! momentum to ~1e-12 of Σ m|u|; the fastest particles (block corners) reach ~2.5 p/(ρc),
//! the free-surface doubling of the release velocity plus the corner, independent of f in
//! 0.1..1. With f = 0 the scheme is the plain lumped-mass update (Sod and Sedov never
//! floor a node: bit-identical results).
//!
//! Scatter to nodes is done in z-layers coloured even/odd (a layer touches node planes k and
//! k+1 only), each layer sequential: sums are identical for any thread count.

pub mod nodes;
pub mod stage;

pub use stage::{DeviatorUpdate, HydroParams, HydroStage};

use crate::grid::{Boundary, Grid};
use crate::material::eos::{Eos, EosModel, FloorCounts, Floors};
use crate::particles::Particles;
use crate::simd::{avx2_dispatch, use_avx2};
use rayon::prelude::*;

/// Raw pointer shared across threads for writes to provably disjoint indices.
#[derive(Clone, Copy)]
pub(crate) struct SyncPtr(pub *mut f64);
unsafe impl Send for SyncPtr {}
unsafe impl Sync for SyncPtr {}
impl SyncPtr {
    #[inline]
    pub(crate) unsafe fn set(&self, i: usize, v: f64) {
        *self.0.add(i) = v;
    }
    #[inline]
    pub(crate) unsafe fn get(&self, i: usize) -> f64 {
        *self.0.add(i)
    }
}

/// One grid node of the preliminary step. The fields of a node sit together so that the 8
/// corners of a particle touch few cache lines in every pass. The order is fixed
/// (`repr(C)`) for the 4-wide loads of `corner_sums_avx2` and `deviator_force_avx2`: (ub, mk),
/// (p, m) and (m, f) are each four consecutive f64.
#[derive(Clone, Copy, Debug, Default)]
#[repr(C)]
pub struct Node {
    /// Old velocity u^n; after `update_nodes`: ū = (u^n + u^{n+1})/2 (m/s).
    pub ub: [f64; 3],
    /// Node volume Σ_p S_np V_p (m³); after `node_velocities`: the kinematic mass
    /// M' = max(M, f ρ̄ V_cell/8) with ρ̄ = M / volume (kg); after `update_nodes`: M (kg).
    /// See "Free surfaces".
    pub mk: f64,
    /// Momentum (kg m/s); after `update_nodes`: new velocity u^{n+1} (m/s).
    pub p: [f64; 3],
    /// Mass (kg); after `update_nodes`: kinetic power per unit mass F·ū/M (W/kg).
    pub m: f64,
    /// Force (N); after `update_nodes`: acceleration F/M (m/s²).
    pub f: [f64; 3],
}

/// Node records of the preliminary step (reused between steps), (nx+1)(ny+1)(nz+1).
#[derive(Clone, Debug, Default)]
pub struct Nodes {
    pub v: Vec<Node>,
    /// Wall-clipped velocity components (bit a for axis a), set by `wall_clip_force`;
    /// `FLOORED` set (and the rest cleared) by `node_velocities`.
    pub clip: Vec<u8>,
    /// Some node is `FLOORED` (set by `node_velocities`, so that no pass scans `clip`).
    pub floored: bool,
}

impl Nodes {
    pub fn new(g: &Grid) -> Nodes {
        let n = g.nodes();
        Nodes { v: vec![Node::default(); n], clip: vec![0; n], floored: false }
    }
    pub fn len(&self) -> usize {
        self.v.len()
    }
    pub fn is_empty(&self) -> bool {
        self.v.is_empty()
    }
    pub fn bytes(&self) -> usize {
        std::mem::size_of::<Node>() * self.v.capacity() + self.clip.capacity()
    }
}

/// Raw pointer to node records shared across threads for writes to provably disjoint nodes.
#[derive(Clone, Copy)]
struct NodePtr(*mut Node);
unsafe impl Send for NodePtr {}
unsafe impl Sync for NodePtr {}
impl NodePtr {
    #[inline(always)]
    #[allow(clippy::mut_from_ref)]
    unsafe fn at(&self, j: usize) -> &mut Node {
        &mut *self.0.add(j)
    }
}

/// Trilinear weights and gradients of the 8 corner nodes of the cell holding a centre.
#[derive(Clone, Copy, Debug)]
pub struct Stencil {
    /// Index of the lower corner node.
    pub base: usize,
    /// Weights S per corner (corner bit 0 = +x, bit 1 = +y, bit 2 = +z).
    pub s: [f64; 8],
    /// Gradients ∇S per corner (1/m).
    pub gs: [[f64; 3]; 8],
}

/// Node index offsets of the 8 corners.
#[inline]
pub fn corner_offsets(g: &Grid) -> [usize; 8] {
    let sx = g.n[0] + 1;
    let sxy = sx * (g.n[1] + 1);
    [0, 1, sx, sx + 1, sxy, sxy + 1, sxy + sx, sxy + sx + 1]
}

/// Stencil of a particle centred at `x` (clamped into the grid).
#[inline]
pub fn stencil(g: &Grid, x: [f64; 3]) -> Stencil {
    stencil_inv(g, &[1.0 / g.dx[0], 1.0 / g.dx[1], 1.0 / g.dx[2]], x)
}

/// `stencil` with the inverse cell sizes precomputed.
#[inline(always)]
pub fn stencil_inv(g: &Grid, inv: &[f64; 3], x: [f64; 3]) -> Stencil {
    let mut c = [0usize; 3];
    let mut w = [[0.0; 2]; 3];
    let mut d = [0.0; 3];
    for a in 0..3 {
        // a slab's cell coordinate: the whole grid's minus its first layer (exact)
        let f = (x[a] - g.origin[a]) * inv[a] - g.first[a] as f64;
        let fl = crate::particles::split_merge::ffloor(f);
        let ci = if fl < 0 { 0 } else { (fl as usize).min(g.n[a] - 1) };
        let xi = (f - ci as f64).clamp(0.0, 1.0);
        c[a] = ci;
        w[a] = [1.0 - xi, xi];
        d[a] = inv[a];
    }
    let base = c[0] + (g.n[0] + 1) * (c[1] + (g.n[1] + 1) * c[2]);
    let mut s = [0.0; 8];
    let mut gs = [[0.0; 3]; 8];
    for k in 0..8 {
        let (a, b, cc) = (k & 1, (k >> 1) & 1, (k >> 2) & 1);
        let sg = |bit: usize| if bit == 1 { 1.0 } else { -1.0 };
        s[k] = w[0][a] * w[1][b] * w[2][cc];
        gs[k] = [sg(a) * d[0] * w[1][b] * w[2][cc], w[0][a] * sg(b) * d[1] * w[2][cc], w[0][a] * w[1][b] * sg(cc) * d[2]];
    }
    Stencil { base, s, gs }
}

/// Run `f(particle range)` over z-layers, even layers in parallel, then odd ones: two
/// layers of one colour never share a node plane. `cell_start` from the remap.
pub fn for_each_layer_coloured(g: &Grid, cell_start: &[u32], f: impl Fn(std::ops::Range<usize>) + Sync) {
    let layer = g.n[0] * g.n[1];
    let nz = g.n[2];
    for colour in 0..2 {
        (0..nz.div_ceil(2)).into_par_iter().for_each(|h| {
            let k = 2 * h + colour;
            if k < nz {
                let r = cell_start[k * layer] as usize..cell_start[(k + 1) * layer] as usize;
                if !r.is_empty() {
                    f(r);
                }
            }
        });
    }
}

/// Particle chunk size for per-particle parallel loops (fixed: results do not depend on it).
pub const CHUNK: usize = 4096;

/// Pass 1: particle mass, momentum and volume to nodes, into node records of any prior
/// content: every node plane is zeroed by the even layer that reaches it first (layer k
/// zeroes planes k and k + 1, and the last even one also plane nz when nz is even), just
/// before its particles add to it, so no separate clearing pass runs over the nodes (the
/// sums are those of a cleared array, bit for bit). Sets every node's `m`, `mk`, `p`;
/// `node_velocities` sets the rest.
pub fn scatter_mass_momentum(g: &Grid, parts: &Particles, cell_start: &[u32], n: &mut Nodes) {
    let nz = g.n[2];
    debug_assert_eq!(n.v.len(), (g.n[0] + 1) * (g.n[1] + 1) * (nz + 1));
    let cx = ScatterCtx { g, parts, cell_start, off: corner_offsets(g), inv: [1.0 / g.dx[0], 1.0 / g.dx[1], 1.0 / g.dx[2]], np: NodePtr(n.v.as_mut_ptr()) };
    let avx2 = use_avx2();
    for colour in 0..2 {
        (0..nz.div_ceil(2)).into_par_iter().for_each(|h| {
            let k = 2 * h + colour;
            if k < nz {
                mass_momentum_layer(&cx, k, colour == 0, avx2);
            }
        });
    }
}

/// What a layer of a particle-to-node scatter reads, and the node records it adds to.
#[derive(Clone, Copy)]
struct ScatterCtx<'a> {
    g: &'a Grid,
    parts: &'a Particles,
    cell_start: &'a [u32],
    off: [usize; 8],
    inv: [f64; 3],
    np: NodePtr,
}

avx2_dispatch! {
    /// [`mass_momentum_layer_impl`], with AVX2 when `avx2` (same bits).
    fn mass_momentum_layer / mass_momentum_layer_avx2 => mass_momentum_layer_impl(cx: &ScatterCtx<'_>, k: usize, zero: bool) -> ()
}

/// The particles of z-layer `k` of [`scatter_mass_momentum`], first zeroing its node
/// planes if `zero` (an even layer). No other thread may touch node planes k, k + 1 (and
/// nz when zeroing the last even layer) meanwhile.
#[inline(always)]
fn mass_momentum_layer_impl(cx: &ScatterCtx<'_>, k: usize, zero: bool) {
    let ScatterCtx { g, parts, cell_start, off, inv, np } = *cx;
    let layer = g.n[0] * g.n[1];
    let plane = (g.n[0] + 1) * (g.n[1] + 1);
    let nz = g.n[2];
    if zero {
        let hi = if k + 2 == nz { k + 3 } else { k + 2 };
        // SAFETY: planes k..hi are reached by no other layer of the even colour.
        unsafe { std::slice::from_raw_parts_mut(np.0.add(k * plane), (hi - k) * plane) }.fill(Node::default());
    }
    for i in cell_start[k * layer] as usize..cell_start[(k + 1) * layer] as usize {
        let st = stencil_inv(g, &inv, [parts.x[0][i], parts.x[1][i], parts.x[2][i]]);
        let mi = parts.mass[i];
        let vi = parts.volume(i);
        let mu = [mi * parts.u[0][i], mi * parts.u[1][i], mi * parts.u[2][i]];
        for k in 0..8 {
            let s = st.s[k];
            // SAFETY: layer colouring makes node planes disjoint between threads.
            let nd = unsafe { np.at(st.base + off[k]) };
            nd.m += s * mi;
            nd.mk += s * vi;
            nd.p[0] += s * mu[0];
            nd.p[1] += s * mu[1];
            nd.p[2] += s * mu[2];
        }
    }
}

/// The node index pairs (low copy, high copy) of every periodic axis, x then y then z
/// (so a fold over them gives corners all their copies), in a fixed order.
fn periodic_pairs(g: &Grid, mut pair: impl FnMut(usize, usize)) {
    let nn = [g.n[0] + 1, g.n[1] + 1, g.n[2] + 1];
    for a in 0..3 {
        if g.boundary[a] != Boundary::Periodic {
            continue;
        }
        let (b, c) = ((a + 1) % 3, (a + 2) % 3);
        for jb in 0..nn[b] {
            for jc in 0..nn[c] {
                let mut lo = [0usize; 3];
                lo[b] = jb;
                lo[c] = jc;
                let mut hi = lo;
                hi[a] = g.n[a];
                pair(g.node_idx(lo[0], lo[1], lo[2]), g.node_idx(hi[0], hi[1], hi[2]));
            }
        }
    }
}

/// Sum the two copies of nodes on periodic axes (x, then y, then z: corners get all
/// copies); `sum(a, b)` sets the chosen fields of both nodes to their sum.
pub fn fold_periodic(g: &Grid, v: &mut [Node], sum: impl Fn(&mut Node, &mut Node)) {
    periodic_pairs(g, |il, ih| {
        let (x, y) = v.split_at_mut(ih);
        sum(&mut x[il], &mut y[0]);
    });
}

/// Sum of `a` and `b` into both (for `fold_periodic`).
#[inline]
pub(crate) fn both(a: &mut f64, b: &mut f64) {
    let s = *a + *b;
    *a = s;
    *b = s;
}

/// Unilateral rigid walls (matter may separate from a wall, never enter it), applied at the
/// nodes of wall faces: the normal momentum is clipped to point away from the wall, and the
/// normal force is limited by `wall_clip_force`. Both act before ū is formed, so the
/// total-energy bookkeeping stays exact (no wall work).
pub fn wall_clip_momentum(g: &Grid, v: &mut [Node]) {
    wall_faces(g, |a, face, j| {
        let p = &mut v[j].p[a];
        if (face == 0 && *p < 0.0) || (face != 0 && *p > 0.0) {
            *p = 0.0;
        }
    });
}

/// See `wall_clip_momentum`: where the new normal velocity u + Δt F/M' would enter the wall
/// (M' the kinematic mass `mk`), the wall's reaction makes it −u (elastic contact within
/// the step): then ū = 0 at the node, the wall does no work and total energy stays exact. A
/// node at rest on the wall keeps 0. Clipped components are marked in `n.clip`.
pub fn wall_clip_force(g: &Grid, n: &mut Nodes, dt: f64) {
    let Nodes { v, clip, .. } = n;
    wall_faces(g, |a, face, j| {
        let nd = &mut v[j];
        let (fv, u, mm) = (nd.f[a], nd.ub[a], nd.mk);
        if mm <= 0.0 {
            return;
        }
        let un = u + dt * fv / mm;
        if (face == 0 && un < 0.0) || (face != 0 && un > 0.0) {
            nd.f[a] = -2.0 * u * mm / dt;
            clip[j] |= 1 << a;
        }
    });
}

/// `Nodes::clip` bit of a node whose volume is below the floor (see `node_velocities`).
pub const FLOORED: u8 = 8;

/// Call `f(axis, face index, node)` for every node on a wall face.
fn wall_faces(g: &Grid, mut f: impl FnMut(usize, usize, usize)) {
    let nn = [g.n[0] + 1, g.n[1] + 1, g.n[2] + 1];
    for a in 0..3 {
        if g.boundary[a] != Boundary::Wall {
            continue;
        }
        let (b, c) = ((a + 1) % 3, (a + 2) % 3);
        for face in [0, g.n[a]] {
            for jb in 0..nn[b] {
                for jc in 0..nn[c] {
                    let mut ix = [0usize; 3];
                    ix[a] = face;
                    ix[b] = jb;
                    ix[c] = jc;
                    f(a, face, g.node_idx(ix[0], ix[1], ix[2]));
                }
            }
        }
    }
}

/// Node velocities u^n = P/M into `ub` (zero where there is no mass), and the node volume
/// (in `mk`, from `scatter_mass_momentum`, periodic copies folded) → kinematic mass
/// M' = M max(1, f V_cell / (8 V_n)), i.e. the node mass with the node volume floored at
/// f V_cell/8 at the node's own mean density M/V_n (see "Free surfaces" in the module
/// doc); floored nodes are marked `FLOORED` (every other bit of `clip` is cleared).
/// Nodes touched by a full cell of matter have V_n ≥ V_cell/8 and keep M' = M (f ≤ 1).
/// The forces are zeroed for `scatter_force`; `n.floored` tells whether any node is floored.
pub fn node_velocities(g: &Grid, n: &mut Nodes, f: f64) {
    let vmin = f * g.cell_volume() / 8.0;
    n.floored = n
        .v
        .par_chunks_mut(CHUNK)
        .zip(n.clip.par_chunks_mut(CHUNK))
        .map(|(out, fl)| {
            let mut any = false;
            for (nd, c) in out.iter_mut().zip(fl.iter_mut()) {
                let (mm, vn) = (nd.m, nd.mk);
                nd.f = [0.0; 3];
                if vn > 0.0 && vn < vmin && mm > 0.0 {
                    nd.mk = mm * (vmin / vn);
                    *c = FLOORED;
                    any = true;
                } else {
                    nd.mk = mm;
                    *c = 0;
                }
                for a in 0..3 {
                    nd.ub[a] = if mm > 0.0 { nd.p[a] / mm } else { 0.0 };
                }
            }
            any
        })
        .reduce(|| false, |a, b| a | b);
}

/// Velocity gradient L[i][j] = Σ_n u_n,i ∂_j S_n from a node velocity field `u(node)`.
#[inline(always)]
pub fn gradient(st: &Stencil, off: &[usize; 8], v: &[Node], u: impl Fn(&Node) -> [f64; 3]) -> [[f64; 3]; 3] {
    let mut l = [[0.0; 3]; 3];
    for k in 0..8 {
        let uk = u(&v[st.base + off[k]]);
        for i in 0..3 {
            for d in 0..3 {
                l[i][d] += uk[i] * st.gs[k][d];
            }
        }
    }
    l
}

/// Artificial viscosity (Pa) for divergence `div` (1/s): compression only.
#[inline]
pub fn viscosity(q_lin: f64, q_quad: f64, rho: f64, c: f64, div: f64, dx: f64) -> f64 {
    if div < 0.0 {
        rho * (q_lin * c * (-div) * dx + q_quad * q_quad * div * div * dx * dx)
    } else {
        0.0
    }
}

/// Linear viscosity in expansion (Pa, ≤ 0) for the limited expansive divergence `div`
/// (1/s, [`limited_expansion`] in the force pass): q = −Q_e ρ c Δx div (0 for div ≤ 0).
/// It damps the dispersive ringing behind release fronts, which in a solid is tension:
/// without it two meeting releases overshoot to ≈ 1.3× their amplitude
/// (validation/solid-heated-slab, spall pair). Limited like the compression q, it acts at
/// kinks and oscillations, not across a smooth ramp: unlimited, it spread release fronts
/// diffusively (width ∝ (Δx t)^½). Dissipative: −q div ≥ 0 goes to heat.
#[inline]
pub fn expansion_viscosity(q_exp: f64, rho: f64, c: f64, div: f64, dx: f64) -> f64 {
    if div > 0.0 {
        -q_exp * rho * c * div * dx
    } else {
        0.0
    }
}

/// Christensen's monotonic limiter (R. B. Christensen, "Godunov methods on a staggered
/// mesh — an improved artificial viscosity", LLNL UCRL-JC-105269, 1990; the form used by
/// LULESH, LLNL-TR-490254): ψ = max(0, min(½(r₋ + r₊), 2r₋, 2r₊, 1)) with r± the ratio of
/// the neighbour cells' velocity gradient along an axis to the cell's own. ψ = 1 where the
/// velocity is linear along the axis (smooth compression: no viscosity), ψ = 0 at a jump.
#[inline]
pub fn christensen_psi(r_lo: f64, r_hi: f64) -> f64 {
    (0.5 * (r_lo + r_hi)).min(2.0 * r_lo).min(2.0 * r_hi).min(1.0).max(0.0)
}

/// Cell-centred ∂u_a/∂x_a of the cell whose lower corner node is `base`, from the old node
/// velocities ū (read through a raw pointer: other threads write only the forces).
#[inline]
unsafe fn cell_strain(np: NodePtr, base: usize, off: &[usize; 8], a: usize, inv: f64) -> f64 {
    let mut s = 0.0;
    for (k, &o) in off.iter().enumerate() {
        let u = (*np.0.add(base + o)).ub[a];
        if k >> a & 1 == 1 {
            s += u;
        } else {
            s -= u;
        }
    }
    0.25 * s * inv
}

/// The limited divergence of a particle in cell `c` (base node `base`) with per-axis
/// gradients `l` (its own, at its centre): compressive components l_a < 0 are scaled by
/// 1 − ψ_a, ψ_a the Christensen limiter of the cell-centred ∂u_a/∂x_a of the cell and its
/// two neighbours along a. A neighbour beyond a non-periodic face is taken equal to the
/// cell (the wall mirror image of ∂u_a/∂x_a; at free faces no jump is assumed). With
/// ψ = 0 everywhere this is the plain divergence l_0 + l_1 + l_2.
#[inline]
fn limited_divergence(g: &Grid, np: NodePtr, off: &[usize; 8], inv: &[f64; 3], c: [usize; 3], base: usize, l: [f64; 3]) -> f64 {
    let stride = [1, g.n[0] + 1, (g.n[0] + 1) * (g.n[1] + 1)];
    let mut d = [0.0; 3];
    for a in 0..3 {
        d[a] = l[a];
        if l[a] >= 0.0 {
            continue;
        }
        // SAFETY: node indices of cells inside the grid; only `ub` is read.
        let dc = unsafe { cell_strain(np, base, off, a, inv[a]) };
        if !(dc < 0.0) {
            continue;
        }
        let n = g.n[a];
        let nb = |lo: bool| -> f64 {
            let periodic = g.boundary[a] == Boundary::Periodic;
            let j = if lo {
                if c[a] > 0 {
                    Some(base - stride[a])
                } else if periodic {
                    Some(base + (n - 1) * stride[a])
                } else {
                    None
                }
            } else if c[a] + 1 < n {
                Some(base + stride[a])
            } else if periodic {
                Some(base - (n - 1) * stride[a])
            } else {
                None
            };
            match j {
                // SAFETY: as above.
                Some(j) => unsafe { cell_strain(np, j, off, a, inv[a]) },
                None => dc,
            }
        };
        let psi = christensen_psi(nb(true) / dc, nb(false) / dc);
        d[a] = (1.0 - psi) * l[a];
    }
    d[0] + d[1] + d[2]
}

/// The divergence the expansion viscosity sees for a particle with stencil `st` (the
/// mirror of [`limited_divergence`], same neighbour rules): its expansive gradient
/// components l_a > 0 scaled by 1 − ψ_a, ψ_a the Christensen limiter of the cell-centred
/// ∂u_a/∂x_a of its cell and the two neighbours along a; ≥ 0. ψ = 1 where the velocity
/// is linear across the three cells (a rarefaction fan, a resolved release ramp: no
/// viscosity, so the front does not diffuse), ψ = 0 at a jump or where ∂u_a/∂x_a changes
/// sign (the ringing behind a release front). With ψ = 0 everywhere: max(0, ∇·u).
#[inline]
fn limited_expansion(g: &Grid, np: NodePtr, off: &[usize; 8], inv: &[f64; 3], st: &Stencil) -> f64 {
    let sx = g.n[0] + 1;
    let stride = [1, sx, sx * (g.n[1] + 1)];
    let c = [st.base % sx, (st.base % stride[2]) / sx, st.base / stride[2]];
    let mut l = [0.0; 3];
    for k in 0..8 {
        // SAFETY: the particle's own cell nodes; only `ub` is read.
        let nd = unsafe { np.at(st.base + off[k]) };
        for d in 0..3 {
            l[d] += nd.ub[d] * st.gs[k][d];
        }
    }
    let mut div = 0.0;
    for a in 0..3 {
        // SAFETY: node indices of cells inside the grid; only `ub` is read.
        let dc = if l[a] > 0.0 { unsafe { cell_strain(np, st.base, off, a, inv[a]) } } else { 0.0 };
        if !(dc > 0.0) {
            div += l[a];
            continue;
        }
        let periodic = g.boundary[a] == Boundary::Periodic;
        let n = g.n[a];
        let lo = if c[a] > 0 { Some(st.base - stride[a]) } else { periodic.then(|| st.base + (n - 1) * stride[a]) };
        let hi = if c[a] + 1 < n { Some(st.base + stride[a]) } else { periodic.then(|| st.base - (n - 1) * stride[a]) };
        // SAFETY: as above.
        let nb = |j: Option<usize>| j.map_or(dc, |j| unsafe { cell_strain(np, j, off, a, inv[a]) });
        div += (1.0 - christensen_psi(nb(lo) / dc, nb(hi) / dc)) * l[a];
    }
    div.max(0.0)
}

/// The directional compression viscosity of one particle ([`DirectionalQ`]): returns
/// (q_dir, n) and scales the isotropic compression q `qc` by 1 − w. `phi` ∈ [0, 1] scales
/// the normal strain rate: 0 unless ∇·u < 0 (q acts only in compression), and with the
/// limiter ∇·u_lim / ∇·u, the share of the compression the limiter finds to be a jump
/// (≈ 0 in smooth convergence and in the noise of the cold gas ahead of a shock, whose
/// heating, and the negative internal energies of its time-centred work, the unlimited
/// ε_n gave: spherical Noh lost 1e-9 of its energy to the floors at 64³).
#[allow(clippy::too_many_arguments)]
#[inline]
fn directional_q(rho_n: &[f64], np: NodePtr, st: &Stencil, off: &[usize; 8], q_lin: f64, q_quad: f64, rho: f64, c: f64, dx: f64, phi: f64, qc: &mut f64) -> (f64, [f64; 3]) {
    let mut gr = [0.0; 3];
    for k in 0..8 {
        let r = rho_n[st.base + off[k]];
        for d in 0..3 {
            gr[d] += r * st.gs[k][d];
        }
    }
    let mag = (gr[0] * gr[0] + gr[1] * gr[1] + gr[2] * gr[2]).sqrt();
    let w = if rho > 0.0 { (mag * dx / (DIR_ETA * rho)).min(1.0) } else { 0.0 };
    if !(w > 0.0) {
        return (0.0, [0.0; 3]);
    }
    let nv = [gr[0] / mag, gr[1] / mag, gr[2] / mag];
    // ε_n = n·(∇u)·n = Σ_k (n·u_k)(n·∇S_k)
    let mut en = 0.0;
    for k in 0..8 {
        // SAFETY: the particle's own cell nodes; only `ub` is read.
        let u = unsafe { np.at(st.base + off[k]) }.ub;
        let gk = st.gs[k];
        en += (nv[0] * u[0] + nv[1] * u[1] + nv[2] * u[2]) * (nv[0] * gk[0] + nv[1] * gk[1] + nv[2] * gk[2]);
    }
    *qc *= 1.0 - w;
    let qd = w * viscosity(q_lin, q_quad, rho, c, phi * en, dx);
    if qd > 0.0 {
        (qd, nv)
    } else {
        (0.0, [0.0; 3])
    }
}

/// Pass 2: artificial viscosity from u^n (into `q`: `viscosity` in compression,
/// `expansion_viscosity` with `q_exp` in expansion) and node forces
/// F_n = Σ_p V_p [(p + q) ∇S_np − s·∇S_np]. With `limiter` the divergence in the
/// compression q is `limited_divergence` (q acts in shocks, not in smooth convergence).
#[allow(clippy::too_many_arguments)]
pub fn scatter_force(g: &Grid, parts: &Particles, cell_start: &[u32], n: &mut Nodes, q: &mut [f64], q_lin: f64, q_quad: f64, limiter: bool, q_exp: f64) {
    scatter_force_with(g, parts, cell_start, n, q, q_lin, q_quad, limiter, q_exp, None)
}

/// Directional compression viscosity (`HydroParams::q_directional`): the node densities
/// it reads and the per-particle stress it writes for the main step.
///
/// The compression q acts as a uniaxial stress −q_n n⊗n along the unit density gradient
/// n = ∇ρ/|∇ρ| (the shock normal), with q_n = `viscosity` of the normal strain rate
/// ε_n = n·(∇u)·n in place of ∇·u: q sees the compression across a shock, not the
/// compression tangential to it (spherical convergence, ε_n = ∂u_r/∂r = 0 ahead of a
/// converging shock) nor the tangential velocity noise of shocked gas. It acts only where
/// ∇·u < 0, and with `q_limiter` on ε_n scaled by the limiter's ∇·u_lim/∇·u
/// (`directional_q`). It is the
/// uniaxial form of the tensor viscosities that act along the direction of compression
/// (Campbell & Shashkov, J. Comput. Phys. 172 (2001) 739; Kolev & Rieben, J. Comput.
/// Phys. 228 (2009) 8336, whose direction is the velocity gradient's; here the density
/// gradient's, which in smooth convergence is the radial one). Where |∇ρ| Δx < η ρ
/// (η = `DIR_ETA`: a uniform state, the direction is noise) the stress blends linearly to
/// the isotropic q of ∇·u: q_iso = (1 − w) q(∇·u) in `q`, q_dir = w q_n here, w = min(1,
/// |∇ρ| Δx / (η ρ)). Work: −q_iso ∇·ū − q_dir n·∇ū·n, the same ū as the node forces
/// F_n += V q_dir (n·∇S_n) n, so total energy stays exact to round-off.
pub struct DirectionalQ<'a> {
    /// Node density M_n / V_n (kg/m³; 0 at empty nodes), `node_densities`.
    pub rho_n: &'a [f64],
    /// Per particle: q_dir (Pa).
    pub qd: &'a mut [f64],
    /// Per particle: the direction n (unit; zero where q_dir = 0).
    pub dir: [&'a mut [f64]; 3],
}

/// Relative density change per cell below which the directional viscosity blends to the
/// isotropic one ([`DirectionalQ`]). 1 %: a resolved shock has |∇ρ|Δx/ρ = O(1); the smooth
/// pre-shock convergence of spherical Noh ≈ 0.05 at 64³; round-off in a uniform state
/// ≈ 1e-15.
pub const DIR_ETA: f64 = 0.01;

/// Node densities M_n / V_n from `scatter_mass_momentum` (before `node_velocities`
/// overwrites the node volume), 0 at empty nodes.
pub fn node_densities(n: &Nodes, out: &mut Vec<f64>) {
    out.resize(n.v.len(), 0.0);
    out.par_chunks_mut(CHUNK).zip(n.v.par_chunks(CHUNK)).for_each(|(o, v)| {
        for (r, nd) in o.iter_mut().zip(v) {
            *r = if nd.mk > 0.0 { nd.m / nd.mk } else { 0.0 };
        }
    });
}

/// [`scatter_force`], with the directional compression viscosity when `dir` is given.
#[allow(clippy::too_many_arguments)]
pub fn scatter_force_with(g: &Grid, parts: &Particles, cell_start: &[u32], n: &mut Nodes, q: &mut [f64], q_lin: f64, q_quad: f64, limiter: bool, q_exp: f64, dir: Option<DirectionalQ<'_>>) {
    let dq = dir.map(|d| DirCtx { rho_n: d.rho_n, qd: SyncPtr(d.qd.as_mut_ptr()), n: [SyncPtr(d.dir[0].as_mut_ptr()), SyncPtr(d.dir[1].as_mut_ptr()), SyncPtr(d.dir[2].as_mut_ptr())] });
    let cx = ForceCtx {
        g,
        parts,
        off: corner_offsets(g),
        inv: [1.0 / g.dx[0], 1.0 / g.dx[1], 1.0 / g.dx[2]],
        np: NodePtr(n.v.as_mut_ptr()),
        qp: SyncPtr(q.as_mut_ptr()),
        dxq: g.cell_volume().cbrt(),
        q_lin,
        q_quad,
        limiter,
        q_exp,
        dq,
    };
    let avx2 = use_avx2();
    for_each_layer_coloured(g, cell_start, |r| force_range(&cx, r, avx2));
}

/// [`DirectionalQ`] as the force pass holds it.
#[derive(Clone, Copy)]
struct DirCtx<'a> {
    rho_n: &'a [f64],
    qd: SyncPtr,
    n: [SyncPtr; 3],
}

/// What a layer of [`scatter_force`] reads, and the node forces and `q` it writes.
#[derive(Clone, Copy)]
struct ForceCtx<'a> {
    g: &'a Grid,
    parts: &'a Particles,
    off: [usize; 8],
    inv: [f64; 3],
    np: NodePtr,
    qp: SyncPtr,
    /// Cell size for the viscosity, V_cell^(1/3) (m).
    dxq: f64,
    q_lin: f64,
    q_quad: f64,
    limiter: bool,
    q_exp: f64,
    dq: Option<DirCtx<'a>>,
}

/// [`force_range_impl`], with AVX2 when `avx2` (same bits).
fn force_range(cx: &ForceCtx<'_>, r: std::ops::Range<usize>, avx2: bool) {
    #[cfg(target_arch = "x86_64")]
    if avx2 {
        // SAFETY: the CPU has AVX2 (checked by the caller).
        return unsafe { force_range_avx2(cx, r) };
    }
    let _ = avx2;
    force_range_impl::<false>(cx, r)
}

/// [`force_range_impl`] compiled with AVX2, with the vector deviator forces.
///
/// # Safety
/// The CPU has AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn force_range_avx2(cx: &ForceCtx<'_>, r: std::ops::Range<usize>) {
    force_range_impl::<true>(cx, r)
}

/// Add the deviator's share of the node forces of one particle, F_n += pt ∇S_n − V s·∇S_n,
/// with the three components of a node in lanes 1..3 of a 4-wide vector loaded from (m, f)
/// (lane 0, the mass, is written back unchanged): the products and sums of the scalar
/// branch of `force_range_impl`, in its order, so the same bits.
///
/// # Safety
/// The CPU has AVX2; the stencil's corner nodes are written by this thread only.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline]
unsafe fn deviator_force_avx2(np: NodePtr, st: &Stencil, off: &[usize; 8], s: &[f64; 6], pt: f64, v: f64) {
    use std::arch::x86_64::*;
    // columns of the symmetric deviator (Voigt xx yy zz xy yz zx), rows in lanes 1..3
    let c0 = _mm256_set_pd(s[5], s[3], s[0], 0.0);
    let c1 = _mm256_set_pd(s[4], s[1], s[3], 0.0);
    let c2 = _mm256_set_pd(s[2], s[4], s[5], 0.0);
    let (ptv, vv) = (_mm256_set1_pd(pt), _mm256_set1_pd(v));
    for k in 0..8 {
        let gk = st.gs[k];
        let g = _mm256_set_pd(gk[2], gk[1], gk[0], 0.0);
        let sg = _mm256_add_pd(_mm256_add_pd(_mm256_mul_pd(c0, _mm256_set1_pd(gk[0])), _mm256_mul_pd(c1, _mm256_set1_pd(gk[1]))), _mm256_mul_pd(c2, _mm256_set1_pd(gk[2])));
        let p = (np.0.add(st.base + off[k]) as *mut f64).add(7);
        let old = _mm256_loadu_pd(p);
        let new = _mm256_add_pd(old, _mm256_sub_pd(_mm256_mul_pd(ptv, g), _mm256_mul_pd(vv, sg)));
        _mm256_storeu_pd(p, _mm256_blend_pd::<0b1110>(old, new));
    }
}

/// The particles `r` (one z-layer) of [`scatter_force`]; no other thread may touch the
/// node planes of the layer meanwhile. `V`: the AVX2 deviator forces (only from
/// `force_range_avx2`).
#[inline(always)]
fn force_range_impl<const V: bool>(cx: &ForceCtx<'_>, r: std::ops::Range<usize>) {
    let ForceCtx { g, parts, off, inv, np, qp, dxq, q_lin, q_quad, limiter, q_exp, dq } = *cx;
    let dev = parts.strength.as_ref();
    let sx = g.n[0] + 1;
    let sxy = sx * (g.n[1] + 1);
    for i in r {
        let st = stencil_inv(g, &inv, [parts.x[0][i], parts.x[1][i], parts.x[2][i]]);
        // SAFETY: layer colouring makes node planes disjoint between threads; the
        // velocities read here are not written in this pass.
        // the plain divergence ∇·u and the one the compression q sees (limited)
        let (div, div_q);
        {
            let mut l = [0.0; 3];
            for k in 0..8 {
                let nd = unsafe { np.at(st.base + off[k]) };
                for d in 0..3 {
                    l[d] += nd.ub[d] * st.gs[k][d];
                }
            }
            div = l[0] + l[1] + l[2];
            div_q = if limiter && div < 0.0 {
                let c = [st.base % sx, (st.base % sxy) / sx, st.base / sxy];
                limited_divergence(g, np, &off, &inv, c, st.base, l).min(0.0)
            } else {
                div
            };
        }
        let mut qc = viscosity(q_lin, q_quad, parts.rho[i], parts.c[i], div_q, dxq);
        let v = parts.volume(i);
        if let Some(d) = dq {
            // the limiter's share of the compression that is a jump, ∇·u_lim / ∇·u ∈ [0, 1]
            let phi = if div < 0.0 { (div_q / div).clamp(0.0, 1.0) } else { 0.0 };
            let (qdi, nv) = directional_q(d.rho_n, np, &st, &off, q_lin, q_quad, parts.rho[i], parts.c[i], dxq, phi, &mut qc);
            // SAFETY: each particle index is visited once.
            unsafe {
                d.qd.set(i, qdi);
                for a in 0..3 {
                    d.n[a].set(i, nv[a]);
                }
            }
            if qdi != 0.0 {
                let t = v * qdi;
                for k in 0..8 {
                    let gk = st.gs[k];
                    let gn = t * (nv[0] * gk[0] + nv[1] * gk[1] + nv[2] * gk[2]);
                    // SAFETY: as below.
                    let nd = unsafe { np.at(st.base + off[k]) };
                    for a in 0..3 {
                        nd.f[a] += gn * nv[a];
                    }
                }
            }
        }
        let qi = qc + expansion_viscosity(q_exp, parts.rho[i], parts.c[i], if q_exp > 0.0 && div > 0.0 { limited_expansion(g, np, &off, &inv, &st) } else { 0.0 }, dxq);
        // SAFETY: each particle index is visited once.
        unsafe { qp.set(i, qi) };
        let pt = v * (parts.p[i] + qi);
        match dev {
            None => {
                for k in 0..8 {
                    let gk = st.gs[k];
                    let nd = unsafe { np.at(st.base + off[k]) };
                    nd.f[0] += pt * gk[0];
                    nd.f[1] += pt * gk[1];
                    nd.f[2] += pt * gk[2];
                }
            }
            Some(sf) => {
                let s = [sf.s[0][i], sf.s[1][i], sf.s[2][i], sf.s[3][i], sf.s[4][i], sf.s[5][i]];
                #[cfg(target_arch = "x86_64")]
                if V {
                    // SAFETY: AVX2 (V); layer colouring as above.
                    unsafe { deviator_force_avx2(np, &st, &off, &s, pt, v) };
                    continue;
                }
                // rows of the symmetric deviator (Voigt xx yy zz xy yz zx)
                let sm = [[s[0], s[3], s[5]], [s[3], s[1], s[4]], [s[5], s[4], s[2]]];
                for k in 0..8 {
                    let gk = st.gs[k];
                    let nd = unsafe { np.at(st.base + off[k]) };
                    for a in 0..3 {
                        let sg = sm[a][0] * gk[0] + sm[a][1] * gk[1] + sm[a][2] * gk[2];
                        nd.f[a] += pt * gk[a] - v * sg;
                    }
                }
            }
        }
    }
}

/// New node velocities and the per-mass kinetic power: after this, `p` = u^{n+1} =
/// u^n + Δt F/M' (kinematic mass), `f` = a = F/M (true lumped mass: the particles' FLIP
/// acceleration; F/M' on wall-clipped components), `ub` = ū, `m` = a·ū = F·ū/M, and `mk`
/// = M (the true mass, for `musl_floored_nodes`). At floored nodes u^{n+1} is provisional.
pub fn update_nodes(n: &mut Nodes, dt: f64) {
    n.v.par_chunks_mut(CHUNK).zip(n.clip.par_chunks(CHUNK)).for_each(|(out, cl)| {
        for (nd, &c) in out.iter_mut().zip(cl) {
            let mm = nd.m;
            if mm > 0.0 {
                let mkj = nd.mk;
                nd.mk = mm;
                let mut w = 0.0;
                for a in 0..3 {
                    let fa = nd.f[a];
                    let kin = fa / mkj;
                    let acc = if c & (1u8 << a) != 0 { kin } else { fa / mm };
                    let u0 = nd.ub[a];
                    let bar = u0 + 0.5 * dt * kin;
                    nd.f[a] = acc;
                    nd.p[a] = u0 + dt * kin;
                    nd.ub[a] = bar;
                    w += acc * bar;
                }
                nd.m = w;
            } else {
                nd.f = [0.0; 3];
                nd.p = [0.0; 3];
                nd.ub = [0.0; 3];
                nd.m = 0.0;
            }
        }
    });
}

/// Pass 3a: particle velocities u_p += Δt Σ_n S_np a_n (FLIP, a = F/M with the true
/// lumped mass, so Σ_p m_p Δu_p = Δt Σ_n F_n exactly), blended with the grid velocity by
/// `pic`.
pub fn flip_velocities(g: &Grid, parts: &mut Particles, n: &Nodes, dt: f64, pic: f64) {
    let off = corner_offsets(g);
    let inv = [1.0 / g.dx[0], 1.0 / g.dx[1], 1.0 / g.dx[2]];
    let len = parts.len();
    let x = &parts.x;
    let [u0, u1, u2] = &mut parts.u;
    let u: [SyncPtr; 3] = [SyncPtr(u0.as_mut_ptr()), SyncPtr(u1.as_mut_ptr()), SyncPtr(u2.as_mut_ptr())];
    let v = &n.v;
    (0..len.div_ceil(CHUNK)).into_par_iter().for_each(|c| {
        for i in c * CHUNK..((c + 1) * CHUNK).min(len) {
            let st = stencil_inv(g, &inv, [x[0][i], x[1][i], x[2][i]]);
            let mut ug = [0.0; 3];
            let mut acc = [0.0; 3];
            for k in 0..8 {
                let nd = &v[st.base + off[k]];
                let s = st.s[k];
                for a in 0..3 {
                    ug[a] += s * nd.p[a];
                    acc[a] += s * nd.f[a];
                }
            }
            // SAFETY: every particle index belongs to exactly one chunk.
            unsafe {
                for a in 0..3 {
                    let flip = u[a].get(i) + dt * acc[a];
                    u[a].set(i, (1.0 - pic) * flip + pic * ug[a]);
                }
            }
        }
    });
}

/// Pass 3b (free surfaces): at floored nodes (`FLOORED`), u^{n+1} becomes the mass-weighted
/// mean of the updated particle velocities, Σ_p S_np m_p u_p^{n+1} / M_n (the MUSL form of
/// MPM), except on wall-clipped components; ū and the kinetic power a·ū follow. The
/// energy bookkeeping holds for any node velocity field ū (stress work and kinetic power
/// use the same ū), so total energy stays exact. Needs `update_nodes` (mk = M) and
/// `flip_velocities` first.
pub fn musl_floored_nodes(g: &Grid, parts: &Particles, cell_start: &[u32], n: &mut Nodes) {
    if !n.floored {
        return;
    }
    let open = |c: u8, a: usize| c & FLOORED != 0 && c & (1u8 << a) == 0;
    // ub := u^n (from ū and the provisional u^{n+1}), p := 0 on the open components
    for (nd, &c) in n.v.iter_mut().zip(&n.clip) {
        for a in 0..3 {
            if open(c, a) {
                nd.ub[a] = 2.0 * nd.ub[a] - nd.p[a];
                nd.p[a] = 0.0;
            }
        }
    }
    let off = corner_offsets(g);
    let inv = [1.0 / g.dx[0], 1.0 / g.dx[1], 1.0 / g.dx[2]];
    let clip = &n.clip;
    let np = NodePtr(n.v.as_mut_ptr());
    for_each_layer_coloured(g, cell_start, |r| {
        for i in r {
            let st = stencil_inv(g, &inv, [parts.x[0][i], parts.x[1][i], parts.x[2][i]]);
            for k in 0..8 {
                let j = st.base + off[k];
                let cj = clip[j];
                if cj & FLOORED == 0 {
                    continue;
                }
                let sm = st.s[k] * parts.mass[i];
                // SAFETY: layer colouring makes node planes disjoint between threads.
                let nd = unsafe { np.at(j) };
                for a in 0..3 {
                    if open(cj, a) {
                        nd.p[a] += sm * parts.u[a][i];
                    }
                }
            }
        }
    });
    fold_periodic_masked(g, n);
    for (nd, &cj) in n.v.iter_mut().zip(&n.clip) {
        if cj & FLOORED == 0 {
            continue;
        }
        let mm = nd.mk;
        let mut w = 0.0;
        for a in 0..3 {
            if open(cj, a) {
                let u1 = nd.p[a] / mm;
                nd.p[a] = u1;
                nd.ub[a] = 0.5 * (nd.ub[a] + u1);
            }
            w += nd.f[a] * nd.ub[a];
        }
        nd.m = w;
    }
}

/// `fold_periodic` of the momentum restricted to floored nodes (the only ones
/// `musl_floored_nodes` fills).
fn fold_periodic_masked(g: &Grid, n: &mut Nodes) {
    periodic_pairs(g, |il, ih| {
        if n.clip[il] & FLOORED != 0 {
            let (x, y) = n.v.split_at_mut(ih);
            for k in 0..3 {
                both(&mut x[il].p[k], &mut y[0].p[k]);
            }
        }
    });
}

/// First particle whose step is not admissible.
#[derive(Clone, Debug)]
pub struct Violation {
    pub particle: usize,
    pub what: String,
}

/// Per-particle context for the deviator hook.
pub struct DeviatorCall<'a> {
    pub hook: &'a dyn DeviatorUpdate,
}

/// Sums over the 8 corners of a particle's stencil in the main step, each in corner order:
/// grid velocity u^{n+1}, power w, acceleration, and the gradients L of u^{n+1} and L̄ of ū
/// (as `gradient`; with `full` false only their diagonals, the rest zero).
#[derive(Clone, Copy)]
struct CornerSums {
    ug: [f64; 3],
    w: f64,
    acc: [f64; 3],
    l: [[f64; 3]; 3],
    lb: [[f64; 3]; 3],
}

/// [`CornerSums`] in scalar code.
#[inline(always)]
fn corner_sums_scalar(v: &[Node], st: &Stencil, off: &[usize; 8], full: bool) -> CornerSums {
    let mut ug = [0.0; 3];
    let mut w = 0.0;
    let mut acc = [0.0; 3];
    let (mut ld, mut lbd) = ([0.0; 3], [0.0; 3]);
    for k in 0..8 {
        // SAFETY: the stencil's cell is clamped into the grid, so its corner nodes exist.
        let nd = unsafe { v.get_unchecked(st.base + off[k]) };
        let s = st.s[k];
        for a in 0..3 {
            ug[a] += s * nd.p[a];
        }
        w += s * nd.m;
        for a in 0..3 {
            acc[a] += s * nd.f[a];
        }
        for d in 0..3 {
            ld[d] += nd.p[d] * st.gs[k][d];
            lbd[d] += nd.ub[d] * st.gs[k][d];
        }
    }
    let (l, lb) = if full {
        (gradient(st, off, v, |nd| nd.p), gradient(st, off, v, |nd| nd.ub))
    } else {
        let diag = |x: [f64; 3]| [[x[0], 0.0, 0.0], [0.0, x[1], 0.0], [0.0, 0.0, x[2]]];
        (diag(ld), diag(lbd))
    };
    CornerSums { ug, w, acc, l, lb }
}

/// [`CornerSums`] with 4-wide AVX2 vectors: one lane per component, so every sum is the
/// scalar one (same products, same order, no fused multiply-add), bit for bit. Loads
/// (p, m), (m, f) and (ub, mk) of a node as four consecutive f64 (`Node` is `repr(C)`).
///
/// # Safety
/// The CPU has AVX2; the stencil's corner nodes lie in `v`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline]
unsafe fn corner_sums_avx2(v: &[Node], st: &Stencil, off: &[usize; 8], full: bool) -> CornerSums {
    use std::arch::x86_64::*;
    let z = _mm256_setzero_pd();
    // lanes: (ug0, ug1, ug2, w), (w, acc0, acc1, acc2), diagonals of L and L̄, rows of L, L̄
    let (mut ugw, mut wacc, mut ld, mut lbd) = (z, z, z, z);
    let (mut l, mut lb) = ([z; 3], [z; 3]);
    for k in 0..8 {
        let nd = v.as_ptr().add(st.base + off[k]) as *const f64;
        let u = _mm256_loadu_pd(nd);
        let pm = _mm256_loadu_pd(nd.add(4));
        let mf = _mm256_loadu_pd(nd.add(7));
        let s = _mm256_set1_pd(st.s[k]);
        let gk = st.gs[k];
        let gv = _mm256_set_pd(0.0, gk[2], gk[1], gk[0]);
        ugw = _mm256_add_pd(ugw, _mm256_mul_pd(s, pm));
        wacc = _mm256_add_pd(wacc, _mm256_mul_pd(s, mf));
        if full {
            for i in 0..3 {
                l[i] = _mm256_add_pd(l[i], _mm256_mul_pd(_mm256_set1_pd(*nd.add(4 + i)), gv));
                lb[i] = _mm256_add_pd(lb[i], _mm256_mul_pd(_mm256_set1_pd(*nd.add(i)), gv));
            }
        } else {
            ld = _mm256_add_pd(ld, _mm256_mul_pd(pm, gv));
            lbd = _mm256_add_pd(lbd, _mm256_mul_pd(u, gv));
        }
    }
    let get = |x: __m256d| {
        let mut o = [0.0; 4];
        _mm256_storeu_pd(o.as_mut_ptr(), x);
        o
    };
    let (a, b) = (get(ugw), get(wacc));
    let (l, lb) = if full {
        let rows = |r: [__m256d; 3]| {
            let (r0, r1, r2) = (get(r[0]), get(r[1]), get(r[2]));
            [[r0[0], r0[1], r0[2]], [r1[0], r1[1], r1[2]], [r2[0], r2[1], r2[2]]]
        };
        (rows(l), rows(lb))
    } else {
        let diag = |x: [f64; 4]| [[x[0], 0.0, 0.0], [0.0, x[1], 0.0], [0.0, 0.0, x[2]]];
        (diag(get(ld)), diag(get(lbd)))
    };
    CornerSums { ug: [a[0], a[1], a[2]], w: a[3], acc: [b[1], b[2], b[3]], l, lb }
}

/// What a chunk of the main step reads and the particle fields it writes.
#[derive(Clone, Copy)]
struct MainCtx<'a> {
    g: &'a Grid,
    off: [usize; 8],
    inv: [f64; 3],
    len: usize,
    v: &'a [Node],
    x: [SyncPtr; 3],
    h: [SyncPtr; 3],
    rho: SyncPtr,
    e: SyncPtr,
    up: [SyncPtr; 3],
    pr: &'a [f64],
    temp: &'a [f64],
    mats: &'a [u16],
    dev: Option<([SyncPtr; 6], SyncPtr)>,
    q: &'a [f64],
    /// The directional viscosity's q_dir and n per particle ([`DirectionalQ`]).
    qdir: Option<(&'a [f64], [&'a [f64]; 3])>,
    /// With floored nodes: their flags and the particle velocities u^n (before
    /// `flip_velocities`), for the kinetic power at floored nodes ([`main_step_with`]).
    musl: Option<(&'a [u8], [&'a [f64]; 3])>,
    dt: f64,
    hook: Option<&'a dyn DeviatorUpdate>,
    flip: Option<f64>,
}

/// [`main_chunk_impl`] with the scalar corner sums.
fn main_chunk(cx: &MainCtx<'_>, c: usize) -> Option<Violation> {
    main_chunk_impl::<false>(cx, c)
}

/// [`main_chunk_impl`] with the AVX2 corner sums (same bits).
///
/// # Safety
/// The CPU has AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn main_chunk_avx2(cx: &MainCtx<'_>, c: usize) -> Option<Violation> {
    main_chunk_impl::<true>(cx, c)
}

/// The particles of chunk `c` (`CHUNK` of them) of [`main_step`]; `V`: AVX2 corner sums
/// (only from `main_chunk_avx2`). Returns the chunk's first violation.
#[inline(always)]
fn main_chunk_impl<const V: bool>(cx: &MainCtx<'_>, c: usize) -> Option<Violation> {
    let MainCtx { g, off, inv, len, v, x, h, rho, e, up, pr, temp, mats, dev, q, qdir, musl, dt, hook, flip } = *cx;
    let mut first: Option<Violation> = None;
    for i in c * CHUNK..((c + 1) * CHUNK).min(len) {
        // SAFETY: every particle index belongs to exactly one chunk.
        unsafe {
            let xc = [x[0].get(i), x[1].get(i), x[2].get(i)];
            let st = stencil_inv(g, &inv, xc);
            debug_assert!(st.base + off[7] < v.len());
            // one walk over the 8 corners for every sum (each in corner order, L and L̄
            // as in `gradient`, bit for bit); without a deviator only their diagonals
            #[cfg(target_arch = "x86_64")]
            let cs = if V { corner_sums_avx2(v, &st, &off, dev.is_some()) } else { corner_sums_scalar(v, &st, &off, dev.is_some()) };
            #[cfg(not(target_arch = "x86_64"))]
            let cs = corner_sums_scalar(v, &st, &off, dev.is_some());
            let CornerSums { ug, mut w, acc, l, lb } = cs;
            if let Some((clip, u0)) = musl {
                // at floored nodes the kinetic power a·ū_n becomes a·ū_p on the open
                // components: ū_n is there the mass-weighted mean of the ū_p (MUSL), so
                // the sum over particles is unchanged, and the particle's share is its
                // own kinetic-energy change
                // (not on the normal of a wall face: `wall_clip_momentum` may have changed
                // u^n there)
                let ub = [0.5 * (u0[0][i] + up[0].get(i)), 0.5 * (u0[1][i] + up[1].get(i)), 0.5 * (u0[2][i] + up[2].get(i))];
                let (sx, sxy) = (g.n[0] + 1, (g.n[0] + 1) * (g.n[1] + 1));
                for k in 0..8 {
                    let j = st.base + off[k];
                    let cj = *clip.get_unchecked(j);
                    if cj & FLOORED == 0 {
                        continue;
                    }
                    let ix = [j % sx, (j % sxy) / sx, j / sxy];
                    let nd = v.get_unchecked(j);
                    let mut dw = 0.0;
                    for a in 0..3 {
                        let wall = g.boundary[a] == Boundary::Wall && (ix[a] == 0 || ix[a] == g.n[a]);
                        if cj & (1u8 << a) == 0 && !wall {
                            dw += nd.f[a] * (ub[a] - nd.ub[a]);
                        }
                    }
                    w += st.s[k] * dw;
                }
            }
            if let Some(pic) = flip {
                for a in 0..3 {
                    let fl = up[a].get(i) + dt * acc[a];
                    up[a].set(i, (1.0 - pic) * fl + pic * ug[a]);
                }
            }
            let r0 = rho.get(i);
            let ptot = pr[i] + q[i];
            // stress work σ:L̄ with σ = s − (p+q) I
            let mut work = -ptot * (lb[0][0] + lb[1][1] + lb[2][2]);
            let mut sdev = [0.0; 6];
            if let Some((sp, _)) = dev {
                for k in 0..6 {
                    sdev[k] = sp[k].get(i);
                }
                work += sdev[0] * lb[0][0] + sdev[1] * lb[1][1] + sdev[2] * lb[2][2]
                    + sdev[3] * (lb[0][1] + lb[1][0])
                    + sdev[4] * (lb[1][2] + lb[2][1])
                    + sdev[5] * (lb[2][0] + lb[0][2]);
            }
            if let Some((qd, nd)) = qdir {
                let qdi = qd[i];
                if qdi != 0.0 {
                    // −q_dir n·L̄·n, L̄ of ū: Σ_k (n·ū_k)(n·∇S_k), as the node forces
                    let nv = [nd[0][i], nd[1][i], nd[2][i]];
                    let mut en = 0.0;
                    for k in 0..8 {
                        let u = v.get_unchecked(st.base + off[k]).ub;
                        let gk = st.gs[k];
                        en += (nv[0] * u[0] + nv[1] * u[1] + nv[2] * u[2]) * (nv[0] * gk[0] + nv[1] * gk[1] + nv[2] * gk[2]);
                    }
                    work -= qdi * en;
                }
            }
            let en = e.get(i) + dt * (work / r0 + w);
            e.set(i, en);
            for a in 0..3 {
                x[a].set(i, xc[a] + dt * ug[a]);
            }
            let div = l[0][0] + l[1][1] + l[2][2];
            let jac = 1.0 + dt * div;
            let sx = [1.0 + dt * l[0][0], 1.0 + dt * l[1][1], 1.0 + dt * l[2][2]];
            let prod = sx[0] * sx[1] * sx[2];
            if !(jac > 0.0) || !(prod > 0.0) || !en.is_finite() {
                if first.is_none() {
                    first = Some(Violation {
                        particle: i,
                        what: format!("inadmissible step: 1 + dt div u = {jac:.3e}, e = {en:.3e}"),
                    });
                }
                continue;
            }
            rho.set(i, r0 / jac);
            // sizes follow the strain rate; the last one takes the exact volume
            // V (1 + Δt ∇·u), consistent with the density update
            let (h0, h1, h2) = (h[0].get(i), h[1].get(i), h[2].get(i));
            let (n0, n1) = (h0 * sx[0], h1 * sx[1]);
            h[0].set(i, n0);
            h[1].set(i, n1);
            h[2].set(i, h0 * h1 * h2 * jac / (n0 * n1));
            if let (Some((sp, ep)), Some(hk)) = (dev, hook) {
                let mut epi = ep.get(i);
                let wp = hk.update(mats[i], &mut sdev, &mut epi, &l, dt, r0 / jac, pr[i], temp[i]);
                let _ = wp; // plastic work is already part of σ:L̄ (total energy)
                for k in 0..6 {
                    sp[k].set(i, sdev[k]);
                }
                ep.set(i, epi);
            }
        }
    }
    first
}

/// Pass 3c (main step, after `flip_velocities` and `musl_floored_nodes`): positions, sizes,
/// density and total energy; optional deviator update with L = ∇u^{n+1}. With `flip` =
/// Some(pic) it also does `flip_velocities` in the same pass (same arithmetic; valid when
/// no node is floored, so that `musl_floored_nodes` has nothing to do in between).
/// Returns the first violation (lowest particle index) if any.
#[allow(clippy::too_many_arguments)]
pub fn main_step(g: &Grid, parts: &mut Particles, n: &Nodes, q: &[f64], dt: f64, hook: Option<&dyn DeviatorUpdate>, flip: Option<f64>) -> Option<Violation> {
    main_step_with(g, parts, n, q, None, None, dt, hook, flip)
}

/// [`main_step`] with the directional viscosity's stress (q_dir, n) of [`DirectionalQ`],
/// and, with `u_old` = the particle velocities u^n saved before `flip_velocities` (floored
/// nodes, `musl_floored_nodes` done), the kinetic power at floored nodes taken with the
/// particle's own mid-step velocity ū_p = (u_p^n + u_p^{n+1})/2 on their open components:
/// Σ_p S_np m_p ū_p = M_n ū_n there (both node velocities are mass-weighted means of the
/// particles'), so the total is the same and total energy stays exact, while each
/// particle's share equals its own kinetic-energy change m_p Σ_n S_np a_n·ū_p. Without
/// it the per-particle split of the total-energy update is exact only in the sum, and
/// cold fast gas (e ≪ u²/2) leaving a wall went below zero internal energy
/// (validation/hydro-noh, spherical Noh at 16³).
#[allow(clippy::too_many_arguments)]
pub fn main_step_with(g: &Grid, parts: &mut Particles, n: &Nodes, q: &[f64], qdir: Option<(&[f64], [&[f64]; 3])>, u_old: Option<[&[f64]; 3]>, dt: f64, hook: Option<&dyn DeviatorUpdate>, flip: Option<f64>) -> Option<Violation> {
    let len = parts.len();
    let musl = if n.floored && flip.is_none() { u_old.map(|u| (&n.clip[..], u)) } else { None };
    let cx = MainCtx {
        g,
        off: corner_offsets(g),
        inv: [1.0 / g.dx[0], 1.0 / g.dx[1], 1.0 / g.dx[2]],
        len,
        v: &n.v,
        x: std::array::from_fn(|a| SyncPtr(parts.x[a].as_mut_ptr())),
        h: std::array::from_fn(|a| SyncPtr(parts.h[a].as_mut_ptr())),
        rho: SyncPtr(parts.rho.as_mut_ptr()),
        e: SyncPtr(parts.e.as_mut_ptr()),
        up: std::array::from_fn(|a| SyncPtr(parts.u[a].as_mut_ptr())),
        pr: &parts.p,
        temp: &parts.temperature,
        mats: &parts.material,
        dev: parts.strength.as_mut().map(|s| (std::array::from_fn(|k| SyncPtr(s.s[k].as_mut_ptr())), SyncPtr(s.eps_p.as_mut_ptr()))),
        q,
        qdir,
        musl,
        dt,
        hook,
        flip,
    };
    let avx2 = use_avx2();
    (0..len.div_ceil(CHUNK))
        .into_par_iter()
        .map(|c| {
            #[cfg(target_arch = "x86_64")]
            if avx2 {
                // SAFETY: the CPU has AVX2.
                return unsafe { main_chunk_avx2(&cx, c) };
            }
            let _ = avx2;
            main_chunk(&cx, c)
        })
        .reduce(|| None, |a, b| match (a, b) {
            (Some(a), Some(b)) => Some(if a.particle <= b.particle { a } else { b }),
            (a, None) => a,
            (None, b) => b,
        })
}

/// Evaluate the EOS for every particle: p, c, T from (ρ, e − u²/2), with floors applied
/// and counted (density, internal energy, sound speed); a fractured particle (Kanel spall,
/// `material::damage`) keeps p ≥ 0 (it carries no tension).
pub fn eos_pass(parts: &mut Particles, eos: &[EosModel], rho_ref: &[f64], floors: &Floors) -> FloorCounts {
    let len = parts.len();
    let rho = SyncPtr(parts.rho.as_mut_ptr());
    let e = SyncPtr(parts.e.as_mut_ptr());
    let p = SyncPtr(parts.p.as_mut_ptr());
    let c = SyncPtr(parts.c.as_mut_ptr());
    let t = SyncPtr(parts.temperature.as_mut_ptr());
    let u = [&parts.u[0], &parts.u[1], &parts.u[2]];
    let mat = &parts.material;
    // a fractured particle (spall damage) carries no tension: p ≥ 0
    let fractured = parts.damage.as_ref().map(|d| d.fractured.as_slice());
    (0..len.div_ceil(CHUNK))
        .into_par_iter()
        .map(|ch| {
            let mut fc = FloorCounts::default();
            for i in ch * CHUNK..((ch + 1) * CHUNK).min(len) {
                let m = mat[i] as usize;
                let model = &eos[m];
                // SAFETY: disjoint chunks.
                unsafe {
                    let mut r = rho.get(i);
                    let rmin = floors.density_fraction * rho_ref[m];
                    if !(r >= rmin) {
                        r = rmin;
                        rho.set(i, r);
                        fc.density += 1;
                    }
                    let ke = 0.5 * (u[0][i] * u[0][i] + u[1][i] * u[1][i] + u[2][i] * u[2][i]);
                    let mut ei = e.get(i) - ke;
                    let emin = model.min_energy(r);
                    if !(ei >= emin) {
                        ei = emin;
                        e.set(i, emin + ke);
                        fc.energy += 1;
                    }
                    let s = model.eval(r, ei);
                    let mut cs = s.c;
                    if !(cs >= floors.sound_speed) {
                        cs = floors.sound_speed;
                        fc.sound_speed += 1;
                    }
                    p.set(i, if fractured.is_some_and(|f| f[i] != 0) { s.p.max(0.0) } else { s.p });
                    c.set(i, cs);
                    t.set(i, s.t);
                }
            }
            fc
        })
        .collect::<Vec<_>>()
        .iter()
        .fold(FloorCounts::default(), |mut a, b| {
            a.add(b);
            a
        })
}

/// Conservation sums: mass (kg), momentum (kg m/s), total energy Σ m e (J), kinetic (J).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Totals {
    pub mass: f64,
    pub momentum: [f64; 3],
    pub energy: f64,
    pub kinetic: f64,
    pub volume: f64,
}

/// Deterministic sums over particles (fixed chunks, ordered combine).
pub fn totals(parts: &Particles) -> Totals {
    let len = parts.len();
    let parts_sums: Vec<Totals> = (0..len.div_ceil(CHUNK))
        .into_par_iter()
        .map(|c| {
            let mut t = Totals::default();
            for i in c * CHUNK..((c + 1) * CHUNK).min(len) {
                let m = parts.mass[i];
                t.mass += m;
                t.energy += m * parts.e[i];
                t.volume += parts.volume(i);
                let mut u2 = 0.0;
                for a in 0..3 {
                    t.momentum[a] += m * parts.u[a][i];
                    u2 += parts.u[a][i] * parts.u[a][i];
                }
                t.kinetic += 0.5 * m * u2;
            }
            t
        })
        .collect();
    let mut t = Totals::default();
    for s in &parts_sums {
        t.mass += s.mass;
        t.energy += s.energy;
        t.kinetic += s.kinetic;
        t.volume += s.volume;
        for a in 0..3 {
            t.momentum[a] += s.momentum[a];
        }
    }
    t
}

/// CFL limit: cfl · min_p min_a Δx_a / (c_p + |u_p|) with the bulk sound speed only (no
/// strength: `HydroStage::cfl_limit` adds the shear modulus); returns (dt, particle index).
pub fn cfl_dt(g: &Grid, parts: &Particles, cfl: f64) -> (f64, usize) {
    let len = parts.len();
    let dxm = g.dx[0].min(g.dx[1]).min(g.dx[2]);
    (0..len.div_ceil(CHUNK))
        .into_par_iter()
        .map(|c| {
            let mut best = (f64::INFINITY, usize::MAX);
            for i in c * CHUNK..((c + 1) * CHUNK).min(len) {
                let um = (parts.u[0][i].powi(2) + parts.u[1][i].powi(2) + parts.u[2][i].powi(2)).sqrt();
                let s = parts.c[i] + um;
                let dt = if s > 0.0 { cfl * dxm / s } else { f64::INFINITY };
                if dt < best.0 {
                    best = (dt, i);
                }
            }
            best
        })
        .reduce(|| (f64::INFINITY, usize::MAX), |a, b| if b.0 < a.0 || (b.0 == a.0 && b.1 < a.1) { b } else { a })
}

#[cfg(test)]
mod limiter_tests {
    use super::christensen_psi;

    #[test]
    fn christensen_psi_is_one_on_linear_velocity_and_zero_at_a_jump() {
        // equal gradients on both sides (linear u): no viscosity
        assert_eq!(christensen_psi(1.0, 1.0), 1.0);
        // a jump: the neighbours do not compress (or expand)
        assert_eq!(christensen_psi(0.0, 0.0), 0.0);
        assert_eq!(christensen_psi(-0.5, 1.0), 0.0);
        // one-sided steepening: limited by 2r
        assert!((christensen_psi(0.2, 1.0) - 0.4).abs() < 1e-15);
        assert!((christensen_psi(0.6, 0.8) - 0.7).abs() < 1e-15);
    }
}
