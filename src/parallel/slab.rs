//! Slab decomposition of the hydro stage (issue 9, METHOD.md §5): the grid is cut along
//! one axis into one block of cells per rank; a rank owns the particles sorted into its
//! block's cells and runs the unchanged hydro kernels (`hydro::HydroStage`) on its block
//! plus ghost layers of the neighbours' cells on each side (overlapping blocks, the
//! paper's "overlap layers"). The ghost layers carry copies of the neighbours' particles,
//! so the node sums, the free-surface floors and the split/merge near a block face see
//! every particle they see on one rank, and the own cells come out as on one rank: what
//! the truncated ghost region gets wrong at its outer face (the nodes there miss the
//! particles beyond) travels inward three cells per advance (node sums → viscosity → node
//! forces → particles, the floored free-surface nodes one more) and two more through the
//! remap and a sliver absorption, and never reaches the own cells within one step.
//!
//! Bit-identical to one rank: the node scatter adds the particles of a z-layer in cell
//! order and the layers of even index before the odd ones; a slab keeps the cell order of
//! the whole grid, and a z slab starts at an even layer (one more ghost layer below when
//! needed), so every node gets its contributions in the same order; the stencil weights
//! (x − origin)/Δx round the same only with the same origin (see the drivers). The
//! scatter remap sums a cell's pieces in source-layer order and by rows in bands that
//! depend on the row count ny: z slabs keep that order.
//!
//! Two drivers:
//! - [`DecomposedHydro`] (`fpic run` under mpirun, slabs along the longest non-periodic
//!   axis, `GHOST` = 4 layers): the state stays replicated (every rank holds all
//!   particles, so outputs, histories, criteria and the other stages are unchanged);
//!   split/merge, EOS and dt run replicated; the preliminary and main step
//!   (`HydroStage::advance`) run on the rank's slab and the advanced fields of the own
//!   particles are all-gathered. The slab grid keeps the whole grid's origin
//!   (`Slab::grid_from_origin`): bit-identical to one rank. Its node arrays span the
//!   cells below the slab too (empty), so memory and the per-node passes are those of the
//!   whole grid on the last rank.
//! - [`Halo`] (`fpic bench hydro` under mpirun, and `fpic run`'s dynamic phases through
//!   `parallel::dist` with `Halo::for_run`; z slabs, `HALO_GHOST` = 5 layers): the
//!   state is distributed; each rank holds only its slab and ghosts, runs the whole step
//!   on them and refreshes the ghost layers from its two neighbours afterwards; particles
//!   that moved into a neighbour's cells are in its ghost layers and become its own
//!   (migration after the main step, before the next split/merge). The benchmark's slab
//!   grid starts at the slab (`Slab::grid`): bit-identical to one rank when the slab
//!   origins are exact in binary (as in `halo_slabs_match_one_rank`), within round-off
//!   otherwise. A run's slab grid (`Slab::grid_in_place`) spans the slab's layers only
//!   but keeps the whole grid's origin and the index of its first layer (`Grid::first`),
//!   so the kernels compute a cell coordinate as on the whole grid and subtract the
//!   integer offset (exact): the bits of one rank. With the origin moved to the slab a
//!   rank and its neighbour round a shared particle's stencil differently, their
//!   redundant split/merge and sliver decisions can disagree, and `decay` (0.04 cells,
//!   not exact in binary) then broke the energy balance by 7.5e-9 at 2 ranks.

use super::{block_range, Comm, GHOST};
use crate::grid::{Boundary, Grid};
use crate::hydro::stage::particle_state;
use crate::hydro::HydroStage;
use crate::particles::Particles;
use crate::solver::stage::{DtLimit, FieldId, Stage, StageError, State};
use std::ops::Range;

/// Ghost layers of the distributed state ([`Halo`]), where each step runs whole on a slab:
/// the remap gets the cell next to the slab's outer face wrong (its sources beyond are
/// missing), a sliver absorbed there one more, and the preliminary and main step carry
/// that error three cells further: 5 layers keep the own cells exact on z slabs (with 4
/// `halo_slabs_match_one_rank` fails at the second step, 1e-7 relative). On blocks with a
/// z cut and another cut the q limiter reads one cell further (its neighbour-cell
/// strain), and the walls clip the boxes at the z cut faces, so the error reaches one
/// layer deeper: 6 layers keep `halo_blocks_z_and_another_cut_with_the_q_limiter` exact.
pub const HALO_GHOST: usize = 6;

/// One rank's slab: own cells `lo..hi` along `axis`, local grid cells `glo..ghi` (own
/// plus ghost layers, clipped at the domain on a non-periodic axis; may reach past it on
/// a periodic one, where the ghosts wrap).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Slab {
    pub axis: usize,
    pub lo: i64,
    pub hi: i64,
    pub glo: i64,
    pub ghi: i64,
}

impl Slab {
    /// Slab `rank` of `ranks` along `axis` with `ghost` layers; a z slab starts at an even
    /// layer (see the module doc).
    pub fn new(grid: &Grid, axis: usize, ranks: usize, rank: usize, ghost: usize) -> Slab {
        let n = grid.n[axis] as i64;
        let (lo, hi) = block_range(grid.n[axis], ranks, rank);
        let (lo, hi) = (lo as i64, hi as i64);
        let periodic = grid.boundary[axis] == Boundary::Periodic && ranks > 1;
        let g = ghost as i64;
        let (mut glo, mut ghi) = if periodic { (lo - g, hi + g) } else { ((lo - g).max(0), (hi + g).min(n)) };
        if axis == 2 && glo.rem_euclid(2) == 1 {
            glo -= 1;
        }
        if !periodic {
            glo = glo.max(0);
            ghi = ghi.min(n);
        }
        Slab { axis, lo, hi, glo, ghi }
    }
    /// The grid of the slab (own and ghost cells). A periodic decomposed axis becomes
    /// free: its ghosts come from the other end.
    pub fn grid(&self, g: &Grid) -> Grid {
        let a = self.axis;
        let mut l = g.clone();
        l.origin[a] = g.origin[a] + self.glo as f64 * g.dx[a];
        l.n[a] = (self.ghi - self.glo) as usize;
        if g.boundary[a] == Boundary::Periodic && l.n[a] != g.n[a] {
            l.boundary[a] = Boundary::Free;
        }
        l
    }
    /// The grid of cells `0..ghi` along the axis (non-periodic), with the whole grid's
    /// origin: a particle's stencil weights (x − origin)/Δx are then the same bits as on
    /// the whole grid (a shifted origin rounds them differently); the cells below `glo`
    /// stay empty.
    pub fn grid_from_origin(&self, g: &Grid) -> Grid {
        let mut l = g.clone();
        l.n[self.axis] = self.ghi as usize;
        l
    }
    /// The grid of the slab's cells `glo..ghi` in the whole grid's coordinates
    /// (`Grid::slab`: the whole grid's origin, the index of its first layer `glo`;
    /// non-periodic axis): a particle's cell coordinate (x − origin)/Δx, its stencil
    /// weights and the cell faces are the bits of the whole grid, and the arrays span the
    /// slab only.
    pub fn grid_in_place(&self, g: &Grid) -> Grid {
        Grid::slab(g, self.axis, self.glo as usize, self.ghi as usize)
    }
    /// Own cells in local indices along the axis.
    fn own_local(&self) -> Range<usize> {
        (self.lo - self.glo) as usize..(self.hi - self.glo) as usize
    }
}

/// Particle index ranges of the cells whose coordinate along `axis` is in `c`, in cell
/// order (`cs`: per-cell particle ranges of a cell-sorted store on `g`).
pub fn runs(g: &Grid, cs: &[u32], axis: usize, c: Range<usize>) -> Vec<Range<usize>> {
    let [nx, ny, nz] = g.n;
    let mut out: Vec<Range<usize>> = Vec::new();
    let mut push = |a: usize, b: usize| {
        let r = cs[a] as usize..cs[b] as usize;
        match out.last_mut() {
            Some(l) if l.end == r.start => l.end = r.end,
            _ => out.push(r),
        }
    };
    match axis {
        0 => {
            for k in 0..nz {
                for j in 0..ny {
                    push(g.idx(c.start, j, k), g.idx(c.start, j, k) + c.len());
                }
            }
        }
        1 => {
            for k in 0..nz {
                push(g.idx(0, c.start, k), g.idx(0, c.start, k) + c.len() * nx);
            }
        }
        _ => push(c.start * nx * ny, c.end * nx * ny),
    }
    out.retain(|r| !r.is_empty());
    out
}

/// Per-cell particle ranges of the store that `runs(g, cs, axis, c)` selects, on the
/// grid of the cells `span` ⊇ `c` along `axis` (the cells of `span` outside `c` empty).
pub(crate) fn local_cell_start(g: &Grid, cs: &[u32], axis: usize, c: Range<usize>, span: Range<usize>) -> Vec<u32> {
    let mut n = g.n;
    n[axis] = span.len();
    let mut out = Vec::with_capacity(n[0] * n[1] * n[2] + 1);
    let mut at = 0u32;
    for k in 0..n[2] {
        for j in 0..n[1] {
            for i in 0..n[0] {
                let mut ix = [i, j, k];
                ix[axis] += span.start;
                out.push(at);
                if c.contains(&ix[axis]) {
                    let q = g.idx(ix[0], ix[1], ix[2]);
                    at += cs[q + 1] - cs[q];
                }
            }
        }
    }
    out.push(at);
    out
}

/// Every f64 field of the store (the optional blocks when present).
pub(super) fn f64_fields(p: &Particles) -> Vec<&Vec<f64>> {
    let mut v: Vec<&Vec<f64>> = Vec::new();
    v.extend(p.x.iter());
    v.extend(p.h.iter());
    v.extend([&p.mass, &p.rho, &p.e, &p.p, &p.c]);
    v.extend(p.u.iter());
    v.push(&p.temperature);
    if let Some(s) = &p.strength {
        v.extend(s.s.iter());
        v.push(&s.eps_p);
    }
    if let Some(d) = &p.damage {
        v.extend([&d.vp, &d.sigma_max]);
    }
    v
}

/// `f64_fields`, mutable, same order.
pub(super) fn f64_fields_mut(p: &mut Particles) -> Vec<&mut Vec<f64>> {
    let Particles { x, h, mass, rho, e, p: pr, c, u, temperature, strength, damage, .. } = p;
    let mut v: Vec<&mut Vec<f64>> = Vec::new();
    v.extend(x.iter_mut());
    v.extend(h.iter_mut());
    v.extend([mass, rho, e, pr, c]);
    v.extend(u.iter_mut());
    v.push(temperature);
    if let Some(s) = strength {
        v.extend(s.s.iter_mut());
        v.push(&mut s.eps_p);
    }
    if let Some(d) = damage {
        v.extend([&mut d.vp, &mut d.sigma_max]);
    }
    v
}

/// The fields `HydroStage::advance` writes: position, size, density, total energy,
/// velocity, and the deviator and plastic strain with strength.
fn advanced_mut(p: &mut Particles) -> Vec<&mut Vec<f64>> {
    let Particles { x, h, rho, e, u, strength, .. } = p;
    let mut v: Vec<&mut Vec<f64>> = Vec::new();
    v.extend(x.iter_mut());
    v.extend(h.iter_mut());
    v.extend([rho, e]);
    v.extend(u.iter_mut());
    if let Some(s) = strength {
        v.extend(s.s.iter_mut());
        v.push(&mut s.eps_p);
    }
    v
}

/// Replace `dst` by the particles of `src` in `runs` (every field, same order).
pub(crate) fn copy_runs(src: &Particles, runs: &[Range<usize>], dst: &mut Particles) {
    let n: usize = runs.iter().map(|r| r.len()).sum();
    if dst.strength.is_some() != src.strength.is_some() || dst.damage.is_some() != src.damage.is_some() {
        *dst = src.clone_shape();
    }
    let cat = |v: &mut Vec<f64>, s: &Vec<f64>| {
        v.clear();
        v.reserve(n);
        for r in runs {
            v.extend_from_slice(&s[r.clone()]);
        }
    };
    dst.body.clear();
    dst.material.clear();
    for r in runs {
        dst.body.extend_from_slice(&src.body[r.clone()]);
        dst.material.extend_from_slice(&src.material[r.clone()]);
    }
    if let (Some(d), Some(s)) = (dst.damage.as_mut(), src.damage.as_ref()) {
        d.fractured.clear();
        for r in runs {
            d.fractured.extend_from_slice(&s.fractured[r.clone()]);
        }
    }
    for (v, s) in f64_fields_mut(dst).into_iter().zip(f64_fields(src)) {
        cat(v, s);
    }
}

/// Whether and how a scene's hydro runs decomposed on `ranks` ranks: the slab axis, or
/// why it stays replicated.
pub fn plan_axis(grid: &Grid, ranks: usize) -> Result<usize, String> {
    // the longest axis that is not periodic (a periodic one would add its wrap copies in
    // another order than one rank does)
    let mut best: Option<usize> = None;
    for a in 0..3 {
        if grid.boundary[a] != Boundary::Periodic && best.is_none_or(|b| grid.n[a] > grid.n[b]) {
            best = Some(a);
        }
    }
    let Some(a) = best else { return Err("every axis is periodic".into()) };
    if grid.n[a] < ranks * GHOST {
        return Err(format!("{} cells along {} are fewer than {} ranks × {GHOST} ghost layers", grid.n[a], ["x", "y", "z"][a], ranks));
    }
    Ok(a)
}

/// Text for `fpic check --ranks N`: which stages of the plan run decomposed on `ranks`
/// ranks and which stay replicated, and the traffic per step.
pub fn describe(grid: &Grid, ranks: usize, plan: &crate::solver::Plan, particles: usize) -> String {
    let mut s = format!("# stages under `mpirun -n {ranks} fpic run`:\n");
    if plan.hydro && super::dist::plan(grid, ranks).is_ok() {
        s += "#   hydro: on the distributed state in the dynamic phases and the between-pulse relaxation (below)\n";
    } else if plan.hydro {
        match plan_axis(grid, ranks) {
            Ok(a) => {
                let ax = ["x", "y", "z"][a];
                let doubles = if plan.strength { 18 } else { 11 };
                s += &format!("#   hydro{}: preliminary and main step decomposed into {ranks} slabs along {ax} with {GHOST} ghost layers:\n", if plan.strength { " + strength" } else { "" });
                for r in 0..ranks {
                    let sl = Slab::new(grid, a, ranks, r, GHOST);
                    s += &format!("#     rank {r:>4}: {ax} cells {}..{} (with ghosts {}..{})\n", sl.lo, sl.hi, sl.glo, sl.ghi);
                }
                s += "#     split/merge, EOS and the CFL limit replicated on every rank (state replicated)\n";
                s += &format!("#     per step: all-gather of {doubles} doubles per particle, {:.2} MiB received per rank\n", (particles * doubles * 8) as f64 * (ranks - 1) as f64 / ranks as f64 / 1048576.0);
            }
            Err(why) => s += &format!("#   hydro: replicated on every rank ({why})\n"),
        }
    }
    if plan.deposition {
        s += "#   deposition: rays banded over the ranks by transverse column, deposits summed exactly (integer quanta); on a distributed state each rank fetches the matter of the cells its rays cross and sends their deposits to the owners (parallel::deposit)\n";
    }
    if plan.damage {
        s += "#   damage: replicated\n";
    }
    if plan.thermal && !(plan.hydro && super::dist::plan(grid, ranks).is_ok()) {
        s += "#   thermal: the state replicated, the conduction decomposed (z slabs or blocks), its temperature field gathered on every rank after each step\n";
    }
    s += if plan.hydro && super::dist::plan(grid, ranks).is_ok() {
        "#   diagnostics, histories, verdict: reduced over the ranks; cell fields (deposited energy, peak maps, snapshots) on each rank's box, gathered onto rank 0, which writes the output\n"
    } else {
        "#   diagnostics, histories, verdict: replicated (identical on every rank); output written by rank 0\n"
    };
    s
}

/// The hydro stage under mpirun with a replicated state: split/merge, EOS and dt on every
/// rank, the preliminary and main step on the rank's slab (see the module doc).
pub struct DecomposedHydro {
    /// Split/merge, EOS, dt, caches and the boundary losses, on the whole state.
    whole: HydroStage,
    /// The preliminary and main step on the slab.
    local: HydroStage,
    slabs: Vec<Slab>,
    rank: usize,
    /// The slab's particles (reused).
    buf: Particles,
    /// The quasi-static relaxation carries node velocities (`Stage::carry_node_velocities`):
    /// the whole step then runs replicated, as on one rank.
    carrying: bool,
}

impl DecomposedHydro {
    /// `make(grid)` builds a hydro stage for a grid (the whole and the slab's).
    pub fn new(grid: &Grid, axis: usize, ranks: usize, rank: usize, make: impl Fn(&Grid) -> Result<HydroStage, String>) -> Result<DecomposedHydro, String> {
        let slabs: Vec<Slab> = (0..ranks).map(|r| Slab::new(grid, axis, ranks, r, GHOST)).collect();
        let local = make(&slabs[rank].grid_from_origin(grid))?;
        Ok(DecomposedHydro { whole: make(grid)?, local, slabs, rank, buf: Particles::default(), carrying: false })
    }

    /// The slab's advance; false when it found a violation.
    fn advance_slab(&mut self, grid: &Grid, parts: &Particles, dt: f64) -> bool {
        let sl = self.slabs[self.rank];
        let cs = self.whole.cell_start();
        let c = sl.glo as usize..sl.ghi as usize;
        let r = runs(grid, cs, sl.axis, c.clone());
        copy_runs(parts, &r, &mut self.buf);
        self.local.set_cache(local_cell_start(grid, cs, sl.axis, c, 0..sl.ghi as usize));
        self.local.advance(&sl.grid_from_origin(grid), &mut self.buf, dt).is_ok()
    }

    /// The advanced fields of the own particles of every rank into `parts`.
    fn gather(&mut self, comm: &dyn Comm, grid: &Grid, parts: &mut Particles) {
        let sl = self.slabs[self.rank];
        let lg = sl.grid_from_origin(grid);
        let lcs = self.local.cell_start().to_vec();
        let mine = runs(&lg, &lcs, sl.axis, sl.lo as usize..sl.hi as usize);
        let mut bytes = Vec::new();
        for v in advanced_mut(&mut self.buf) {
            for r in &mine {
                for x in &v[r.clone()] {
                    bytes.extend_from_slice(&x.to_le_bytes());
                }
            }
        }
        let all = comm.all_gather_bytes(&bytes);
        let cs = self.whole.cell_start().to_vec();
        for (r, b) in all.iter().enumerate() {
            let s = self.slabs[r];
            let theirs = runs(grid, &cs, s.axis, s.lo as usize..s.hi as usize);
            let mut words = b.chunks_exact(8).map(|c| f64::from_le_bytes(c.try_into().unwrap_or([0; 8])));
            for v in advanced_mut(parts) {
                for q in &theirs {
                    for (x, w) in v[q.clone()].iter_mut().zip(&mut words) {
                        *x = w;
                    }
                }
            }
        }
    }
}

impl Stage for DecomposedHydro {
    fn name(&self) -> &'static str {
        "hydro"
    }
    fn reads(&self) -> &'static [FieldId] {
        self.whole.reads()
    }
    fn writes(&self) -> &'static [FieldId] {
        self.whole.writes()
    }
    fn dt_limit(&self, state: &State) -> Option<DtLimit> {
        self.whole.dt_limit(state)
    }
    fn invalidate(&mut self) {
        self.whole.invalidate();
    }
    fn cache(&self) -> Vec<u32> {
        self.whole.cache()
    }
    fn set_cache(&mut self, cache: Vec<u32>) {
        self.whole.set_cache(cache);
    }
    fn carry_node_velocities(&mut self, on: bool) -> bool {
        let r = self.whole.carry_node_velocities(on);
        self.carrying = on && r;
        r
    }
    fn carried_nodes(&mut self) -> Option<&mut crate::solver::relax::NodeMomentum> {
        self.whole.carried_nodes()
    }
    fn run(&mut self, state: &mut State, dt: f64) -> Result<(), StageError> {
        if self.carrying {
            return self.whole.run(state, dt);
        }
        let comm = super::world();
        let before = self.whole.lost.lost_energy;
        self.whole.prepare(&state.grid, &mut state.particles);
        state.boundary_energy_loss += self.whole.lost.lost_energy - before;
        let ok = self.advance_slab(&state.grid, &state.particles, dt);
        let [bad] = super::any(&*comm, [!ok]);
        if !bad {
            self.gather(&*comm, &state.grid, &mut state.particles);
            return Ok(());
        }
        // a violation on some slab (own or ghost particle): the whole step as on one rank
        // on every rank, which reports the violation one rank reports
        match self.whole.advance(&state.grid, &mut state.particles, dt) {
            Ok(()) => Ok(()),
            Err(v) => {
                let p = &state.particles;
                let cell = if v.particle < p.len() { state.grid.cell_of([p.x[0][v.particle], p.x[1][v.particle], p.x[2][v.particle]]) } else { None };
                Err(StageError::Violation { what: v.what, particle: v.particle, cell, time: state.time, state: particle_state(p, v.particle) })
            }
        }
    }
}

/// The ghost exchange of a distributed state on z slabs: each rank holds the particles of
/// its slab's cells (own and ghost), sorted by cell.
///
/// After each step a rank sends each neighbour its own layers that are the neighbour's
/// ghosts (`ghost` layers; the extra layer below that keeps a z slab at an even start
/// stays empty: the own cells need `ghost` filled layers only) and replaces its ghosts in
/// place by what it receives, both directions at once (`Comm::neighbour_exchange`). A
/// message is the per-cell counts (4 bytes a cell) and per particle: body and material
/// (2 + 2 bytes), the fracture flag with damage, and the state the next step starts from —
/// position, size, mass, density, total energy and velocity (12 doubles), the deviator and
/// plastic strain with strength, the pore volume and largest tension with damage: 100
/// bytes per particle for a gas. Pressure, sound speed and temperature are outputs of the
/// EOS pass, which the next step's `prepare` evaluates again from ρ and e before any use
/// (the remap does not carry them, see `particles::split_merge`). Without strength they
/// are not sent and the ghosts get 0: a ghost's CFL limit is then that of its EOS sound
/// speed alone, not below the one its owner computes, so the minimum over the ranks is
/// unchanged. With strength they are sent (the CFL limit reads the shear modulus at p, T).
pub struct Halo {
    pub slab: Slab,
    /// Lower and upper neighbour ranks (None at a non-periodic domain face).
    pub lower: Option<usize>,
    pub upper: Option<usize>,
    /// Every rank's slab (the neighbours' ghost ranges say what to send them).
    slabs: Vec<Slab>,
    /// Ghost layers filled on each side.
    ghost: usize,
    /// Domain length along z (m), for the positions of ghosts across a periodic face.
    length: f64,
    /// Bytes sent and received by `exchange` so far.
    pub sent: u64,
    pub received: u64,
    /// Wall-clock seconds of `exchange` so far: packing, the messages (transfer and
    /// waiting for the neighbours), unpacking into the store.
    pub pack_s: f64,
    pub wait_s: f64,
    pub unpack_s: f64,
    /// Message buffers, reused: to the lower and the upper neighbour, from them.
    bufs: [Vec<u8>; 4],
    /// Pressure, sound speed and temperature are sent without strength too (runs: the
    /// ghosts are then exact copies, so diagnostics may read them).
    eos: bool,
}

impl Halo {
    /// The halo of `rank` of `ranks` on `grid` (z slabs, `ghost` layers). Errors when a
    /// block is thinner than its ghost layers (they would need a second neighbour).
    pub fn new(grid: &Grid, ranks: usize, rank: usize, ghost: usize) -> Result<Halo, String> {
        let slabs: Vec<Slab> = (0..ranks).map(|r| Slab::new(grid, 2, ranks, r, ghost)).collect();
        for s in &slabs {
            if (s.hi - s.lo) < (ghost as i64 + 1) {
                return Err(format!("a z block of {} layers is thinner than {} ghost layers + 1", s.hi - s.lo, ghost));
            }
        }
        let periodic = grid.boundary[2] == Boundary::Periodic && ranks > 1;
        let lower = if rank > 0 { Some(rank - 1) } else if periodic { Some(ranks - 1) } else { None };
        let upper = if rank + 1 < ranks { Some(rank + 1) } else if periodic { Some(0) } else { None };
        Ok(Halo { slab: slabs[rank], lower, upper, slabs, ghost, length: grid.dx[2] * grid.n[2] as f64, sent: 0, received: 0, pack_s: 0.0, wait_s: 0.0, unpack_s: 0.0, bufs: Default::default(), eos: false })
    }

    /// The halo of a run's distributed state (`parallel::dist`, non-periodic z): each
    /// rank's grid is its slab's layers in the whole grid's coordinates
    /// (`Slab::grid_in_place`), and the messages carry pressure, sound speed and
    /// temperature as well.
    pub fn for_run(grid: &Grid, ranks: usize, rank: usize, ghost: usize) -> Result<Halo, String> {
        if grid.boundary[2] == Boundary::Periodic {
            return Err("z is periodic".into());
        }
        let mut h = Halo::new(grid, ranks, rank, ghost)?;
        h.eos = true;
        Ok(h)
    }

    /// The particles of `parts` (a store sorted by cell with ranges `cs` on `lg`) that
    /// the neighbours' ghosts copy, packed as by `exchange`: own layers `layers`.
    pub fn pack(&self, lg: &Grid, parts: &Particles, cs: &[u32], layers: Range<usize>) -> Vec<u8> {
        let mut b = Vec::new();
        pack_into(&mut b, parts, cs, lg.n[0] * lg.n[1], layers, self.eos);
        b
    }

    /// Decode a message of `cells` cells (as `pack` writes it, checked by
    /// `message_particles`) into slots `r` of `p`.
    pub fn decode_into(&self, b: &[u8], cells: usize, p: &mut Particles, r: Range<usize>) {
        decode(b, cells, p, r, 0.0, self.eos);
    }

    /// f64 fields per particle of a message (as `pack` writes them for a store like `p`).
    pub fn message_fields(&self, p: &Particles) -> usize {
        sent_f64(p, self.eos).len()
    }

    /// A store shaped like `like` with `n` particles (every field zero), to decode into.
    pub fn store_of(like: &Particles, n: usize) -> Particles {
        let mut p = like.clone_shape();
        p.body.resize(n, 0);
        p.material.resize(n, 0);
        if let Some(d) = p.damage.as_mut() {
            d.fractured.resize(n, 0);
        }
        for v in f64_fields_mut(&mut p) {
            v.resize(n, 0.0);
        }
        p
    }

    /// Every rank's slab.
    pub fn slabs(&self) -> &[Slab] {
        &self.slabs
    }

    /// Own particles (local indices) of a store on the slab grid `lg` with ranges `cs`.
    pub fn own(&self, lg: &Grid, cs: &[u32]) -> Range<usize> {
        let layer = lg.n[0] * lg.n[1];
        let o = self.slab.own_local();
        cs[o.start * layer] as usize..cs[o.end * layer] as usize
    }

    /// Filled ghost layers of slab `s` below and above its own cells.
    fn filled(&self, s: &Slab) -> (usize, usize) {
        (((s.lo - s.glo) as usize).min(self.ghost), (s.ghi - s.hi) as usize)
    }

    /// Own local layers that are the lower and the upper neighbour's ghosts (empty
    /// without that neighbour).
    fn send_layers(&self) -> (Range<usize>, Range<usize>) {
        let o = self.slab.own_local();
        let kl = self.lower.map_or(0, |r| self.filled(&self.slabs[r]).1);
        let ku = self.upper.map_or(0, |r| self.filled(&self.slabs[r]).0);
        (o.start..o.start + kl, o.end - ku..o.end)
    }

    /// The messages to the lower and the upper neighbour (empty without that neighbour).
    pub fn packs(&self, lg: &Grid, parts: &Particles, cs: &[u32]) -> (Vec<u8>, Vec<u8>) {
        let layer = lg.n[0] * lg.n[1];
        let (l, u) = self.send_layers();
        let (mut pl, mut pu) = (Vec::new(), Vec::new());
        if self.lower.is_some() {
            pack_into(&mut pl, parts, cs, layer, l, self.eos);
        }
        if self.upper.is_some() {
            pack_into(&mut pu, parts, cs, layer, u, self.eos);
        }
        (pl, pu)
    }

    /// Refresh the ghost layers after a step: send the own layers the neighbours need,
    /// receive theirs, and rewrite `parts` (sorted by cell) and its ranges `cs` in place as
    /// [empty padding | lower ghosts | own | upper ghosts]. Errors on a malformed message.
    pub fn exchange(&mut self, comm: &dyn Comm, lg: &Grid, parts: &mut Particles, cs: &mut [u32]) -> Result<(), String> {
        let layer = lg.n[0] * lg.n[1];
        let o = self.slab.own_local();
        let t0 = std::time::Instant::now();
        let (l, u) = self.send_layers();
        let (kl, ku) = self.filled(&self.slab);
        let me = self.slab;
        let shift = |r: Option<usize>, below: bool| -> f64 {
            match r.map(|r| self.slabs[r]) {
                Some(s) if below && s.lo > me.lo => -self.length,
                Some(s) if !below && s.lo < me.lo => self.length,
                _ => 0.0,
            }
        };
        let (dz_l, dz_u) = (shift(self.lower, true), shift(self.upper, false));
        let (lower, upper) = (self.lower, self.upper);
        let [to_lower, to_upper, from_lower, from_upper] = &mut self.bufs;
        to_lower.clear();
        to_upper.clear();
        if lower.is_some() {
            pack_into(to_lower, parts, cs, layer, l, self.eos);
        }
        if upper.is_some() {
            pack_into(to_upper, parts, cs, layer, u, self.eos);
        }
        let t1 = std::time::Instant::now();
        comm.neighbour_exchange(lower, to_lower, upper, to_upper, from_lower, from_upper);
        let t2 = std::time::Instant::now();
        self.sent += (to_lower.len() + to_upper.len()) as u64;
        self.received += (from_lower.len() + from_upper.len()) as u64;
        let nf = sent_f64(parts, self.eos).len();
        let damage = parts.damage.is_some();
        let (cells_l, cells_u) = (if lower.is_some() { kl * layer } else { 0 }, if upper.is_some() { ku * layer } else { 0 });
        let nl = message_particles(from_lower, cells_l, nf, damage)?;
        let nu = message_particles(from_upper, cells_u, nf, damage)?;
        // the store: own particles moved (only when the lower ghost count changes), ghosts
        // written from the messages
        let own = cs[o.start * layer] as usize..cs[o.end * layer] as usize;
        let no = own.len();
        let (ghost_l, ghost_u) = (0..nl, nl + no..nl + no + nu);
        relayout(&mut parts.body, &own, nl, nu);
        relayout(&mut parts.material, &own, nl, nu);
        if let Some(d) = parts.damage.as_mut() {
            relayout(&mut d.fractured, &own, nl, nu);
        }
        for v in f64_fields_mut(parts) {
            relayout(v, &own, nl, nu);
        }
        for (msg, cells, r, dz) in [(&*from_lower, cells_l, ghost_l, dz_l), (&*from_upper, cells_u, ghost_u, dz_u)] {
            decode(msg, cells, parts, r, dz, self.eos);
        }
        // the ranges: empty padding, lower ghosts, own (shifted), upper ghosts
        let pad = (o.start - kl) * layer;
        cs[..pad].fill(0);
        let mut at = 0u32;
        for (c, n) in cs[pad..o.start * layer].iter_mut().zip(counts(from_lower, cells_l)) {
            *c = at;
            at += n;
        }
        let start = own.start as u32;
        for c in &mut cs[o.start * layer..=o.end * layer] {
            *c = *c - start + nl as u32;
        }
        at = (nl + no) as u32;
        let top = cs.len() - 1;
        for (c, n) in cs[o.end * layer..top].iter_mut().zip(counts(from_upper, cells_u)) {
            *c = at;
            at += n;
        }
        cs[top] = at;
        self.pack_s += (t1 - t0).as_secs_f64();
        self.wait_s += (t2 - t1).as_secs_f64();
        self.unpack_s += t2.elapsed().as_secs_f64();
        Ok(())
    }
}

/// The f64 fields a halo message carries, in message order (see `Halo`): the pressure,
/// sound speed and temperature only with strength or `eos`.
fn sent_f64(p: &Particles, eos: bool) -> Vec<&Vec<f64>> {
    let mut v: Vec<&Vec<f64>> = Vec::new();
    v.extend(p.x.iter());
    v.extend(p.h.iter());
    v.extend([&p.mass, &p.rho, &p.e]);
    v.extend(p.u.iter());
    if p.strength.is_some() || eos {
        v.extend([&p.p, &p.c, &p.temperature]);
    }
    if let Some(s) = &p.strength {
        v.extend(s.s.iter());
        v.push(&s.eps_p);
    }
    if let Some(d) = &p.damage {
        v.extend([&d.vp, &d.sigma_max]);
    }
    v
}

/// `sent_f64`, mutable, same order; then the fields not sent (set to 0 on the ghosts).
#[allow(clippy::type_complexity)]
fn sent_f64_mut(p: &mut Particles, eos: bool) -> (Vec<&mut Vec<f64>>, Vec<&mut Vec<f64>>) {
    let Particles { x, h, mass, rho, e, p: pr, c, u, temperature, strength, damage, .. } = p;
    let (mut v, mut rest): (Vec<&mut Vec<f64>>, Vec<&mut Vec<f64>>) = (Vec::new(), Vec::new());
    v.extend(x.iter_mut());
    v.extend(h.iter_mut());
    v.extend([mass, rho, e]);
    v.extend(u.iter_mut());
    if strength.is_some() || eos {
        v.extend([pr, c, temperature]);
    } else {
        rest.extend([pr, c, temperature]);
    }
    if let Some(s) = strength {
        v.extend(s.s.iter_mut());
        v.push(&mut s.eps_p);
    }
    if let Some(d) = damage {
        v.extend([&mut d.vp, &mut d.sigma_max]);
    }
    (v, rest)
}

/// Make `v` [nl slots | the own items `own` | nu slots], moving the own items only when
/// they start elsewhere.
fn relayout<T: Copy + Default>(v: &mut Vec<T>, own: &Range<usize>, nl: usize, nu: usize) {
    let no = own.len();
    if nl != own.start {
        if v.len() < nl + no {
            v.resize(nl + no, T::default());
        }
        v.copy_within(own.clone(), nl);
    }
    v.resize(nl + no + nu, T::default());
}

/// Split the front `k` bytes off `rest`.
fn take<'a>(rest: &mut &'a mut [u8], k: usize) -> &'a mut [u8] {
    let (a, b) = std::mem::take(rest).split_at_mut(k);
    *rest = b;
    a
}

/// Write into `b` the message of the particles in local z-layers `layers`: the per-cell
/// counts, body and material, the fracture flag with damage, then each field of `sent_f64`.
fn pack_into(b: &mut Vec<u8>, p: &Particles, cs: &[u32], layer: usize, layers: Range<usize>, eos: bool) {
    let (c0, c1) = (layers.start * layer, layers.end * layer);
    let r = cs[c0] as usize..cs[c1] as usize;
    let n = r.len();
    let fields = sent_f64(p, eos);
    let flags = if p.damage.is_some() { n } else { 0 };
    b.clear();
    b.resize((c1 - c0) * 4 + 4 * n + flags + 8 * n * fields.len(), 0);
    let mut rest = &mut b[..];
    for (o, w) in take(&mut rest, (c1 - c0) * 4).chunks_exact_mut(4).zip(cs[c0..=c1].windows(2)) {
        o.copy_from_slice(&(w[1] - w[0]).to_le_bytes());
    }
    for ((o, bd), m) in take(&mut rest, 4 * n).chunks_exact_mut(4).zip(&p.body[r.clone()]).zip(&p.material[r.clone()]) {
        o[..2].copy_from_slice(&bd.to_le_bytes());
        o[2..].copy_from_slice(&m.to_le_bytes());
    }
    if let Some(d) = &p.damage {
        take(&mut rest, n).copy_from_slice(&d.fractured[r.clone()]);
    }
    for v in fields {
        for (o, x) in take(&mut rest, 8 * n).chunks_exact_mut(8).zip(&v[r.clone()]) {
            o.copy_from_slice(&x.to_le_bytes());
        }
    }
}

/// The per-cell counts of a message of `cells` cells (none when it is empty).
pub(super) fn counts(b: &[u8], cells: usize) -> impl Iterator<Item = u32> + '_ {
    b[..(cells * 4).min(b.len())].chunks_exact(4).map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]))
}

/// Particles in a message of `cells` cells with `nf` f64 fields; an error when its length
/// does not match its counts.
pub(super) fn message_particles(b: &[u8], cells: usize, nf: usize, damage: bool) -> Result<usize, String> {
    if b.is_empty() && cells == 0 {
        return Ok(0);
    }
    let n: usize = counts(b, cells).map(|c| c as usize).sum();
    let want = cells * 4 + n * (4 + usize::from(damage) + 8 * nf);
    if b.len() != want || n > u32::MAX as usize / 2 {
        return Err(format!("halo message of {} bytes, expected {want} for {cells} cells and {n} particles", b.len()));
    }
    Ok(n)
}

/// Write the particles of a message (checked by `message_particles`) into slots `r` of
/// `p`, positions shifted by `dz` along z; the fields not sent get 0.
fn decode(b: &[u8], cells: usize, p: &mut Particles, r: Range<usize>, dz: f64, eos: bool) {
    let n = r.len();
    if n == 0 {
        return;
    }
    let mut at = cells * 4;
    for ((q, bd), m) in b[at..at + 4 * n].chunks_exact(4).zip(&mut p.body[r.clone()]).zip(&mut p.material[r.clone()]) {
        *bd = u16::from_le_bytes([q[0], q[1]]);
        *m = u16::from_le_bytes([q[2], q[3]]);
    }
    at += 4 * n;
    if let Some(d) = p.damage.as_mut() {
        d.fractured[r.clone()].copy_from_slice(&b[at..at + n]);
        at += n;
    }
    let (sent, rest) = sent_f64_mut(p, eos);
    for (k, v) in sent.into_iter().enumerate() {
        let dst = &mut v[r.clone()];
        for (x, q) in dst.iter_mut().zip(b[at..at + 8 * n].chunks_exact(8)) {
            *x = f64::from_le_bytes([q[0], q[1], q[2], q[3], q[4], q[5], q[6], q[7]]);
        }
        // z of a ghost across a periodic face (adding 0 would turn −0 into +0)
        if k == 2 && dz != 0.0 {
            dst.iter_mut().for_each(|x| *x += dz);
        }
        at += 8 * n;
    }
    for v in rest {
        v[r.clone()].fill(0.0);
    }
}

/// Append particles `r` of `src` to `dst` (every field).
#[cfg(test)]
fn append(dst: &mut Particles, src: &Particles, r: Range<usize>) {
    dst.body.extend_from_slice(&src.body[r.clone()]);
    dst.material.extend_from_slice(&src.material[r.clone()]);
    if let (Some(d), Some(s)) = (dst.damage.as_mut(), src.damage.as_ref()) {
        d.fractured.extend_from_slice(&s.fractured[r.clone()]);
    }
    for (v, s) in f64_fields_mut(dst).into_iter().zip(f64_fields(src)) {
        v.extend_from_slice(&s[r.clone()]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hydro::HydroParams;
    use crate::particles::init::{fill, CellInit};
    use crate::validate::hydro::gas;
    use std::cell::Cell;

    /// A hot dense gas block releasing into vacuum, off the cell faces (free surfaces,
    /// floored nodes, slivers, matter leaving through the free x faces), with a
    /// discontinuity across the slab faces and a shear flow, on `g` (a slab of `whole`
    /// or the whole grid).
    fn fill_block(whole: &Grid, g: &Grid, st: &HydroStage) -> Particles {
        let zl = whole.n[2] as f64 * whole.dx[2];
        fill(g, &st.eos, |x| {
            let inside = x[0] > 0.13 && x[0] < 0.41 && x[2] > 0.07 && x[2] < zl - 0.11;
            let hot = x[2] < 0.3 * zl || x[2] > 0.61 * zl;
            inside.then(|| CellInit { body: 0, material: 0, rho: if hot { 1.0 } else { 0.125 }, e_internal: if hot { 2.5 } else { 2.0 }, u: [0.0, 0.0, 0.3 * x[0]] })
        })
        .unwrap()
    }

    /// In-process message passing: `exchange_bytes` returns what rank `src` packed for
    /// this phase (first call: its message up, second: down).
    struct InProcess<'a> {
        packs: &'a [(Vec<u8>, Vec<u8>)],
        calls: Cell<usize>,
    }
    impl Comm for InProcess<'_> {
        fn rank(&self) -> usize {
            0
        }
        fn size(&self) -> usize {
            1
        }
        fn barrier(&self) {}
        fn all_gather_bytes(&self, data: &[u8]) -> Vec<Vec<u8>> {
            vec![data.to_vec()]
        }
        fn broadcast_bytes(&self, _root: usize, _data: &mut Vec<u8>) {}
        fn sum_u64(&self, _v: &mut [u64]) {}
        fn exchange_bytes(&self, _dest: Option<usize>, _data: &[u8], src: Option<usize>) -> Vec<u8> {
            let k = self.calls.get();
            self.calls.set(k + 1);
            match src {
                Some(r) if k == 0 => self.packs[r].1.clone(),
                Some(r) => self.packs[r].0.clone(),
                None => Vec::new(),
            }
        }
    }

    /// The own particles of every slab, in rank order, are the one-rank particles bit for
    /// bit after each of 12 steps, on 2 and 3 z slabs with `HALO_GHOST` layers (free x faces,
    /// periodic y, walls in z), without and with Christensen's q limiter (the scenes'
    /// default, which reads the neighbour cells' strain).
    #[test]
    fn halo_slabs_match_one_rank() {
        let mut g = Grid::new([0.0; 3], [1.0 / 16.0; 3], [10, 3, 30]);
        g.boundary = [Boundary::Free, Boundary::Periodic, Boundary::Wall];
        let mats = vec![gas(1.4)];
        for (ranks, q_limiter) in [(2usize, false), (3, false), (2, true), (3, true)] {
            let make = |g: &Grid| HydroStage::new(g, &mats, HydroParams { q_limiter, ..HydroParams::default() }).unwrap();
            let mut one = make(&g);
            let mut p1 = fill_block(&g, &g, &one);
            let mut halos: Vec<Halo> = (0..ranks).map(|r| Halo::new(&g, ranks, r, HALO_GHOST).unwrap()).collect();
            let mut ranks_st: Vec<(Grid, HydroStage, Particles)> = halos
                .iter()
                .map(|h| {
                    let lg = h.slab.grid(&g);
                    let st = make(&lg);
                    let p = fill_block(&g, &lg, &st);
                    (lg, st, p)
                })
                .collect();
            for step in 0..12 {
                let (dt1, _) = one.cfl_limit(&g, &p1);
                let dt = ranks_st.iter().map(|(lg, st, lp)| st.cfl_limit(lg, lp).0).fold(f64::INFINITY, f64::min);
                assert_eq!(dt, dt1, "{ranks} ranks, step {step}: dt");
                one.step(&g, &mut p1, dt).unwrap();
                for (lg, st, lp) in ranks_st.iter_mut() {
                    st.step(lg, lp, dt).unwrap();
                }
                let mut cat = p1.clone_shape();
                for ((lg, st, lp), h) in ranks_st.iter().zip(&halos) {
                    append(&mut cat, lp, h.own(lg, st.cell_start()));
                }
                assert_eq!(cat.len(), p1.len(), "{ranks} ranks, step {step}: particle count");
                for (k, (a, b)) in f64_fields(&cat).into_iter().zip(f64_fields(&p1)).enumerate() {
                    for i in 0..a.len() {
                        assert!(a[i].to_bits() == b[i].to_bits(), "{ranks} ranks, step {step}: field {k} of particle {i}: {} vs {}", a[i], b[i]);
                    }
                }
                assert_eq!(cat.body, p1.body);
                let packs: Vec<(Vec<u8>, Vec<u8>)> = ranks_st.iter().zip(&halos).map(|((lg, st, lp), h)| h.packs(lg, lp, st.cell_start())).collect();
                for ((lg, st, lp), h) in ranks_st.iter_mut().zip(halos.iter_mut()) {
                    let fake = InProcess { packs: &packs, calls: Cell::new(0) };
                    let mut cs = st.cell_start().to_vec();
                    h.exchange(&fake, lg, lp, &mut cs).unwrap();
                    st.set_cache(cs);
                }
            }
            assert!(one.lost.lost_mass > 0.0, "matter leaves through the free faces");
        }
    }
}
