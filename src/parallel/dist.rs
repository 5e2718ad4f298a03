//! The distributed state of `fpic run` under mpirun (issue 9): during the dynamic phase
//! of a pulse each rank holds only the particles of its z slab plus `HALO_GHOST` ghost
//! layers of each neighbour's (`slab::Halo::for_run`), runs the deposition, the whole
//! hydro step (split/merge, EOS, preliminary and main step with strength), damage and the
//! EOS refresh on them, and refreshes the ghosts from its neighbours after every step.
//! The rank's grid spans its slab's layers only (`Slab::grid_in_place`: the hydro's node
//! arrays, cell ranges and remap scratch scale with the slab), in the whole grid's
//! coordinates, so its arithmetic is that of one rank.
//! The ghosts are then exact copies of the neighbours' own particles (every field is
//! sent), so anything computed per cell on the rank's store is right on its own cells,
//! and a maximum over its store is a maximum over own particles and copies.
//!
//! Global quantities: dt is the minimum of the ranks' CFL limits (a tie goes to the lower
//! rank, whose particle comes first in the one-rank order); maxima are folded over the
//! ranks; sums (energies, the energy given by the beam, the boundary losses) are the
//! ranks' own-particle sums added in rank order — the same terms as on one rank in
//! another order, so they differ from it at round-off (documented in docs/mpi.md); cell
//! fields (the matter the rays see, peak maps, snapshots) are assembled from every rank's
//! own cells (contiguous in the cell order: z is the slowest index). At the end of the
//! phase (and for a checkpoint) the own particles are gathered in rank order, which is the
//! one-rank particle order, with the per-cell ranges of the whole grid.

use super::slab::{copy_runs, local_cell_start, plan_axis, runs, Halo, HALO_GHOST};
use super::{world, Comm};
use crate::grid::{Boundary, Grid};
use crate::hydro::stage::particle_state;
use crate::hydro::HydroStage;
use crate::particles::Particles;
use crate::solver::diagnostics::CriteriaTracker;
use crate::solver::stage::{DtLimit, Stage, StageError, State};
use crate::solver::transfer::CellMatter;
use std::ops::Range;
use std::rc::Rc;

/// What the deposition needs from a distributed state.
pub trait Spread {
    /// The whole grid's matter from a rank's (right on its own cells).
    fn matter(&self, cm: CellMatter) -> CellMatter;
    /// Whether particle `i` of the rank's store is its own (not a ghost copy).
    fn is_own(&self, i: usize) -> bool;
    /// Sum over the ranks, in rank order.
    fn sum(&self, x: f64) -> f64;
}

/// The own particles of the rank's store: a range once the store is sorted by cell (after
/// the first step), else a mask by the layer of the particle's centre.
enum Own {
    Range(Range<usize>),
    Mask(Vec<bool>),
}

/// A rank's part of the distributed state and its hydro stage.
pub struct Distributed {
    comm: Rc<dyn Comm>,
    halo: Halo,
    /// The rank's grid: its slab's layers `glo..ghi` (own and ghost) in the whole grid's
    /// coordinates (`Slab::grid_in_place`).
    lg: Grid,
    hydro: HydroStage,
    own: Own,
    /// Cells per z layer.
    layer: usize,
    /// The state is distributed now (between `scatter` and `gather`).
    pub active: bool,
}

/// Whether a grid's dynamic phase can run on a distributed state on `ranks` ranks (the
/// reason when not): the slabs must cut a non-periodic z, the longest non-periodic axis,
/// into blocks of at least `HALO_GHOST` + 1 layers.
pub fn plan(grid: &Grid, ranks: usize) -> Result<(), String> {
    let a = plan_axis(grid, ranks)?;
    if a != 2 {
        return Err(format!("the slabs cut {} (the distributed state cuts z)", ["x", "y", "z"][a]));
    }
    Halo::for_run(grid, ranks, 0, HALO_GHOST).map(|_| ())
}

impl Distributed {
    /// The distributed state of the calling rank when the run is under mpirun with more
    /// than one rank and `plan` allows it; `make(grid)` builds a hydro stage.
    pub fn for_run(grid: &Grid, make: impl Fn(&Grid) -> Result<HydroStage, String>) -> Result<Option<Distributed>, String> {
        let comm = world();
        if comm.size() == 1 || plan(grid, comm.size()).is_err() {
            return Ok(None);
        }
        let halo = Halo::for_run(grid, comm.size(), comm.rank(), HALO_GHOST)?;
        let lg = halo.slab.grid_in_place(grid);
        let hydro = make(&lg)?;
        Ok(Some(Distributed { comm, halo, lg, hydro, own: Own::Mask(vec![]), layer: grid.n[0] * grid.n[1], active: false }))
    }

    /// Keep of the replicated `st.particles` only the rank's slab with its ghost layers.
    /// `whole_cs`: the per-cell ranges of the whole grid's last remap (empty before the
    /// first), which the rank's first remap continues from as one rank's does.
    pub fn scatter(&mut self, st: &mut State, whole_cs: &[u32]) {
        let g = &st.grid;
        let sl = self.halo.slab;
        let (lo, hi, end, glo) = (sl.lo as usize, sl.hi as usize, sl.ghi as usize, sl.glo as usize);
        let start = lo - lo.min(HALO_GHOST);
        let mut local = Particles::default();
        if whole_cs.len() == g.cells() + 1 {
            copy_runs(&st.particles, &runs(g, whole_cs, 2, start..end), &mut local);
            let cs = local_cell_start(g, whole_cs, 2, start..end, glo..end);
            self.own = Own::Range(cs[(lo - glo) * self.layer] as usize..cs[(hi - glo) * self.layer] as usize);
            self.hydro.set_cache(cs);
        } else {
            let p = &st.particles;
            let layer_of = |i: usize| (((p.x[2][i] - g.origin[2]) / g.dx[2]).floor().max(0.0) as usize).min(g.n[2] - 1);
            let keep: Vec<usize> = (0..p.len()).filter(|&i| (start..end).contains(&layer_of(i))).collect();
            let mut rs: Vec<Range<usize>> = Vec::new();
            for &i in &keep {
                match rs.last_mut() {
                    Some(r) if r.end == i => r.end = i + 1,
                    _ => rs.push(i..i + 1),
                }
            }
            copy_runs(p, &rs, &mut local);
            self.own = Own::Mask(keep.iter().map(|&i| (lo..hi).contains(&layer_of(i))).collect());
            self.hydro.set_cache(Vec::new());
        }
        st.particles = local;
        self.active = true;
    }

    /// The rank's own particles and ghost copies (for `fpic check` and the memory report).
    pub fn counts(&self, p: &Particles) -> (usize, usize) {
        let own = (0..p.len()).filter(|&i| self.is_own(i)).count();
        (own, p.len() - own)
    }

    /// The CFL limit over the ranks (every rank gets the same).
    pub fn dt_limit(&self, st: &State) -> Option<DtLimit> {
        let p = &st.particles;
        let (dt, i) = self.hydro.cfl_limit(&self.lg, p);
        let cell = if i < p.len() { st.grid.cell_of([p.x[0][i], p.x[1][i], p.x[2][i]]) } else { None };
        let code = |c: Option<[usize; 3]>| c.map_or([-1.0; 3], |c| c.map(|x| x as f64));
        let mut mine = vec![dt];
        mine.extend(code(cell));
        let mut best = (f64::INFINITY, None);
        for v in self.comm.all_gather_f64(&mine) {
            if v.len() == 4 && v[0] < best.0 {
                best = (v[0], (v[1] >= 0.0).then(|| [v[1] as usize, v[2] as usize, v[3] as usize]));
            }
        }
        best.0.is_finite().then(|| DtLimit { dt: best.0, reason: "cfl".into(), cell: best.1 })
    }

    /// The hydro step on the rank's store. The boundary losses are those of the own
    /// particles (the rank's remap also drops ghost pieces beyond its grid's upper face),
    /// summed over the ranks.
    pub fn run_hydro(&mut self, st: &mut State, dt: f64) -> Result<(), StageError> {
        let loss = self.own_loss(&st.grid, &st.particles);
        // one rank falls back to the reference remap when any box reaches past the
        // neighbour cells: every rank does when one of them finds such an own particle
        let fits = crate::particles::split_merge::scatter_fits(&self.lg, &st.particles, self.hydro.cell_start(), &|i| self.is_own(i));
        if super::any(&*self.comm, [!fits])[0] {
            self.hydro.invalidate();
        }
        self.hydro.prepare(&self.lg, &mut st.particles);
        st.boundary_energy_loss += self.comm.sum(loss);
        self.hydro.advance(&self.lg, &mut st.particles, dt).map_err(|v| {
            let p = &st.particles;
            let cell = if v.particle < p.len() { st.grid.cell_of([p.x[0][v.particle], p.x[1][v.particle], p.x[2][v.particle]]) } else { None };
            StageError::Violation { what: v.what, particle: v.particle, cell, time: st.time, state: particle_state(p, v.particle) }
        })
    }

    /// Energy (J) of the parts of the own particles' boxes outside the whole domain on its
    /// free and outflow axes, which the remap removes (the remap's rule, `lost_outside`:
    /// the fraction of the box inside along each open axis).
    fn own_loss(&self, g: &Grid, p: &Particles) -> f64 {
        let open: Vec<usize> = (0..3).filter(|&a| matches!(g.boundary[a], Boundary::Free | Boundary::Outflow)).collect();
        let top = g.max();
        let mut loss = 0.0;
        for i in (0..p.len()).filter(|&i| self.is_own(i)) {
            let mut inside = 1.0;
            for &a in &open {
                let (lo, hi) = (p.x[a][i] - 0.5 * p.h[a][i], p.x[a][i] + 0.5 * p.h[a][i]);
                if lo < g.origin[a] - 1e-9 * g.dx[a] || hi > top[a] + 1e-9 * g.dx[a] {
                    inside *= (hi.min(top[a]) - lo.max(g.origin[a])).max(0.0) / (hi - lo);
                }
            }
            if inside < 1.0 {
                loss += p.mass[i] * (1.0 - inside) * p.e[i];
            }
        }
        loss
    }

    /// The rank's hydro forgets its remap ranges (a retried step), as one rank's does.
    pub fn invalidate(&mut self) {
        self.hydro.invalidate();
    }

    /// Refresh the ghost layers from the neighbours after an accepted step.
    pub fn exchange(&mut self, st: &mut State) -> Result<(), String> {
        let mut cs = self.hydro.cell_start().to_vec();
        if cs.len() != self.lg.cells() + 1 {
            return Err("distributed state: no remap ranges to exchange".into());
        }
        self.halo.exchange(&*self.comm, &self.lg, &mut st.particles, &mut cs)?;
        self.own = Own::Range(self.halo.own(&self.lg, &cs));
        self.hydro.set_cache(cs);
        Ok(())
    }

    /// Every rank's own particles in rank order (the one-rank order) on every rank, and
    /// the whole grid's per-cell ranges (the cache of the replicated hydro). Streamed: the
    /// ranks broadcast their own particles in turn and each message is decoded into the
    /// whole store and dropped, so a rank holds the whole store and one rank's message at
    /// once. `release`: the rank's store `p` is emptied after packing (the end of a
    /// phase), else kept (a checkpoint).
    pub fn gather(&self, p: &mut Particles, release: bool) -> Result<(Particles, Vec<u32>), String> {
        let cs = self.hydro.cell_start();
        if cs.len() != self.lg.cells() + 1 {
            return Err("distributed state: gathered before its first step".into());
        }
        let sl = self.halo.slab;
        let mut mine = self.halo.pack(&self.lg, p, cs, (sl.lo - sl.glo) as usize..(sl.hi - sl.glo) as usize);
        let like = p.clone_shape();
        if release {
            *p = p.clone_shape();
        }
        let own = self.halo.own(&self.lg, cs).len();
        let counts: Vec<usize> = self.comm.all_gather_f64(&[own as f64]).iter().map(|v| v.first().map_or(0, |&x| x as usize)).collect();
        let total: usize = counts.iter().sum();
        let mut whole = Halo::store_of(&like, total);
        let nf = self.halo.message_fields(&like);
        let mut wcs = Vec::with_capacity(self.layer * self.halo.slabs().last().map_or(0, |s| s.hi as usize) + 1);
        let mut at = 0usize;
        let me = self.comm.rank();
        for (r, s) in self.halo.slabs().iter().enumerate() {
            let cells = (s.hi - s.lo) as usize * self.layer;
            let mut msg = if r == me { std::mem::take(&mut mine) } else { Vec::new() };
            self.comm.broadcast_bytes(r, &mut msg);
            let n = super::slab::message_particles(&msg, cells, nf, like.damage.is_some())?;
            if n != counts[r] || at + n > total {
                return Err(format!("distributed state: rank {r} sent {n} particles, announced {}", counts[r]));
            }
            self.halo.decode_into(&msg, cells, &mut whole, at..at + n);
            let mut c = at as u32;
            for k in super::slab::counts(&msg, cells) {
                wcs.push(c);
                c += k;
            }
            at += n;
        }
        wcs.push(at as u32);
        Ok((whole, wcs))
    }

    /// Every rank's tracker folded in rank order (each observed its store: own particles
    /// and ghost copies), on every rank.
    pub fn merged_criteria(&self, c: &CriteriaTracker, s: &crate::scene::Scene) -> Result<CriteriaTracker, String> {
        let bytes = serde_json::to_vec(c).map_err(|e| e.to_string())?;
        let all = self.comm.all_gather_bytes(&bytes);
        let parse = |b: &[u8]| serde_json::from_slice::<CriteriaTracker>(b).map_err(|e| format!("criteria of a rank: {e}"));
        let mut out = parse(&all[0])?;
        for b in &all[1..] {
            out.merge(&parse(b)?);
        }
        out.attach(s);
        Ok(out)
    }

    /// The whole grid's cell data (`ncomp` values per cell) from every rank's own cells.
    pub fn assemble(&self, v: &[f64], ncomp: usize) -> Vec<f64> {
        let sl = self.halo.slab;
        let r = sl.lo as usize * self.layer * ncomp..sl.hi as usize * self.layer * ncomp;
        let bytes: Vec<u8> = v[r].iter().flat_map(|x| x.to_le_bytes()).collect();
        self.comm.all_gather_bytes(&bytes).iter().flat_map(|b| b.chunks_exact(8).map(|c| f64::from_le_bytes(c.try_into().unwrap_or([0; 8]))).collect::<Vec<_>>()).collect()
    }

    /// Element-wise maxima over the ranks, folded in rank order.
    pub fn maxes(&self, v: &mut [f64]) {
        for (k, x) in self.comm.all_gather_f64(v).iter().enumerate() {
            for (a, &b) in v.iter_mut().zip(x) {
                *a = if k == 0 { b } else { a.max(b) };
            }
        }
    }

    /// Element-wise sums over the ranks, added in rank order.
    pub fn sums(&self, v: &mut [f64]) {
        for (k, x) in self.comm.all_gather_f64(v).iter().enumerate() {
            for (a, &b) in v.iter_mut().zip(x) {
                *a = if k == 0 { b } else { *a + b };
            }
        }
    }

    /// The values of the rank whose first entry (a distance) is smallest; a tie goes to
    /// the lower rank. Every rank passes the same length.
    pub fn nearest(&self, v: &[f64]) -> Vec<f64> {
        let mut best: Option<Vec<f64>> = None;
        for x in self.comm.all_gather_f64(v) {
            if best.as_ref().is_none_or(|b| x[0] < b[0]) {
                best = Some(x);
            }
        }
        best.unwrap_or_else(|| v.to_vec())
    }

    /// Bytes of the rank's particle store (its allocated fields).
    pub fn store_bytes(p: &Particles) -> usize {
        p.mass.capacity() * 8 * (15 + p.strength.as_ref().map_or(0, |_| 7) + p.damage.as_ref().map_or(0, |_| 2)) + p.body.capacity() * 4 + p.damage.as_ref().map_or(0, |d| d.fractured.capacity())
    }
}

/// The replicated hydro stage's stand-in while the state is distributed: the phase steps
/// the rank's slab stage (`Distributed::run_hydro`), and the replicated stage, whose node
/// arrays and remap scratch span the whole grid, is needed only between pulses (the
/// relaxation); `fpic run` drops it at the scatter and builds it again at the gather when
/// a pulse follows. It keeps the remap ranges it is given (a checkpoint's, the gather's)
/// for the next scatter.
#[derive(Default)]
pub struct Parked {
    cache: Vec<u32>,
}

impl Stage for Parked {
    fn name(&self) -> &'static str {
        "hydro"
    }
    fn reads(&self) -> &'static [crate::solver::stage::FieldId] {
        &[]
    }
    fn writes(&self) -> &'static [crate::solver::stage::FieldId] {
        &[]
    }
    fn dt_limit(&self, _state: &State) -> Option<DtLimit> {
        None
    }
    fn run(&mut self, _state: &mut State, _dt: f64) -> Result<(), StageError> {
        Err(StageError::Fatal("the replicated hydro stage ran while the state is distributed".into()))
    }
    fn cache(&self) -> Vec<u32> {
        self.cache.clone()
    }
    fn set_cache(&mut self, cache: Vec<u32>) {
        self.cache = cache;
    }
}

impl Spread for Distributed {
    fn matter(&self, cm: CellMatter) -> CellMatter {
        let sl = self.halo.slab;
        let r = sl.lo as usize * self.layer..sl.hi as usize * self.layer;
        let mat: Vec<u8> = cm.material[r].iter().flat_map(|m| m.to_le_bytes()).collect();
        let material = self.comm.all_gather_bytes(&mat).iter().flat_map(|b| b.chunks_exact(2).map(|c| u16::from_le_bytes([c[0], c[1]])).collect::<Vec<_>>()).collect();
        CellMatter { mass: self.assemble(&cm.mass, 1), density: self.assemble(&cm.density, 1), material }
    }
    fn is_own(&self, i: usize) -> bool {
        match &self.own {
            Own::Range(r) => r.contains(&i),
            Own::Mask(m) => m.get(i).copied().unwrap_or(false),
        }
    }
    fn sum(&self, x: f64) -> f64 {
        self.comm.sum(x)
    }
}

/// Bytes per particle of a store (15 doubles, 7 more with strength, 2 more with damage,
/// body and material, the fracture flag) and of a halo message (`Halo::for_run`).
fn particle_bytes(strength: bool, damage: bool) -> (usize, usize) {
    let extra = 7 * usize::from(strength) + 2 * usize::from(damage);
    (8 * (15 + extra) + 4 + usize::from(damage), 4 + usize::from(damage) + 8 * (15 + extra))
}

/// Bytes per cell of the deposition's whole-grid arrays on every rank: the cell matter the
/// rays see (mass, density, material: 18), the J per cell of the step (8), the specific
/// energy deposited per cell (8) and the cached trace of a whole bunch (18).
const DEPOSITION_CELL_BYTES: usize = 52;

/// Bytes of a hydro stage's grid-sized arrays on `g`: the node records and clip flags, the
/// per-cell particle ranges and the remap's spare ones.
fn grid_bytes(g: &Grid) -> usize {
    g.nodes() * (std::mem::size_of::<crate::hydro::Node>() + 1) + 8 * (g.cells() + 1)
}

/// Text for `fpic check --ranks N`: the distributed state of the dynamic phases on
/// `ranks` ranks — per rank its z layers, its own particles and ghost copies and the
/// bytes of its particle store, from the initial particles per z layer `layers` — or why
/// the state stays replicated.
pub fn describe(grid: &Grid, ranks: usize, layers: &[usize], strength: bool, damage: bool) -> String {
    if let Err(why) = plan(grid, ranks) {
        return format!("#   dynamic phase: replicated state on every rank ({why})\n");
    }
    let (pb, mb) = particle_bytes(strength, damage);
    let total: usize = layers.iter().sum();
    let mib = |n: usize| n as f64 / 1048576.0;
    let mut s = format!("#   dynamic phase: distributed state (parallel::dist), z slabs with {HALO_GHOST} ghost layers per side; one rank holds {total} particles, {:.2} MiB\n", mib(total * pb));
    let (mut largest, mut largest_grid) = (0, 0);
    for r in 0..ranks {
        let sl = super::slab::Slab::new(grid, 2, ranks, r, HALO_GHOST);
        let (lo, hi) = (sl.lo as usize, sl.hi as usize);
        let (start, end) = (lo - lo.min(HALO_GHOST), sl.ghi as usize);
        let own: usize = layers[lo..hi].iter().sum();
        let ghosts: usize = layers[start..lo].iter().sum::<usize>() + layers[hi..end].iter().sum::<usize>();
        let sent: usize = [(r > 0, lo..(lo + HALO_GHOST).min(hi)), (r + 1 < ranks, hi.saturating_sub(HALO_GHOST).max(lo)..hi)].into_iter().filter(|x| x.0).map(|x| layers[x.1].iter().sum::<usize>()).sum();
        largest = largest.max((own + ghosts) * pb);
        let slab_grid = sl.grid_in_place(grid);
        let gb = grid_bytes(&slab_grid);
        largest_grid = largest_grid.max(gb);
        s += &format!("#     rank {r:>4}: own z layers {lo}..{hi}, store {start}..{end}: {own} own particles + {ghosts} ghost copies, {:.2} MiB; slab grid layers {}..{}, {:.2} MiB of node arrays and cell ranges; halo messages {:.2} MiB out per step\n", mib((own + ghosts) * pb), sl.glo, sl.ghi, mib(gb), mib(sent * mb + 4 * grid.n[0] * grid.n[1] * HALO_GHOST * 2));
    }
    s += &format!("#     largest rank: store {:.2} MiB = {:.0}% of one rank's, slab grid {:.2} MiB = {:.0}% of one rank's (at the start; the stepper keeps a backup copy of the store; the deposition's cell matter and field, {:.2} MiB, and the pulse's rays stay whole on every rank)\n", mib(largest), 100.0 * largest as f64 / (total * pb).max(1) as f64, mib(largest_grid), 100.0 * largest_grid as f64 / grid_bytes(grid).max(1) as f64, mib(grid.cells() * DEPOSITION_CELL_BYTES));
    s += "#     gathered on every rank at the end of each dynamic phase (streamed: one rank's particles at a time) and for checkpoints; between pulses (relaxation, thermal) the state is replicated\n";
    s
}
