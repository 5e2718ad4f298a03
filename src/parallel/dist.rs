//! The distributed state of `fpic run` under mpirun (issue 9): during the dynamic phase
//! of a pulse each rank holds only the particles of its box of a px × py × pz block
//! decomposition (`block`: the fewest ghost cells, or `FPIC_BLOCKS`; z slabs are
//! 1 × 1 × P) plus `HALO_GHOST` ghost layers of cells on each side with a neighbour, runs
//! the deposition, the whole hydro step (split/merge, EOS, preliminary and main step with
//! strength), damage and the EOS refresh on them, and refreshes the ghosts from its
//! neighbours after every step (`block::BlockHalo`: x, then y, then z).
//! The rank's grid spans its box only (`Block::grid`: the hydro's node arrays, cell ranges
//! and remap scratch scale with the box), in the whole grid's coordinates, so its
//! arithmetic is that of one rank.
//! The ghosts are exact copies of the neighbours' own particles (every field is sent), so
//! anything computed per cell on the rank's store is right on its own cells, and a
//! maximum over its store is a maximum over own particles and copies.
//!
//! Global quantities: dt is the minimum of the ranks' CFL limits (a tie goes to the lower
//! rank); maxima are folded over the ranks; sums (energies, the energy given by the beam,
//! the boundary losses) are the ranks' own-particle sums added in rank order — the same
//! terms as on one rank in another order, so they differ from it at round-off (documented
//! in docs/mpi.md); cell fields (the matter the rays see, peak maps, snapshots) are
//! assembled from every rank's own cells, row by row. The state stays distributed across
//! the pulses; at the end of the run (and for a checkpoint) the own particles are
//! gathered onto rank 0 in the one-rank particle order (by cell of the whole grid), with
//! the per-cell ranges of the whole grid (`gather_root`).
//! Between pulses the cooling runs on the rank's box grid (`solver::stages::ThermalStage::
//! cool_distributed`, the cells' increments to the ghost cells by `exchange_cells`) and
//! the relaxation too (`solver::relax::relax_distributed`: the rank's hydro with carried
//! node velocities, `set_relaxation`, `relax_step`, the ghost nodes' velocities from their
//! owners, `exchange_nodes`; exact sums over the own nodes and particles, `sum_exact`),
//! with the one-rank result bit for bit.

use super::block::{self, BlockHalo, Region};
use super::slab::{copy_runs, Halo};
use super::{world, Comm};
use crate::grid::{Boundary, Grid};
use crate::hydro::stage::particle_state;
use crate::hydro::HydroStage;
use crate::particles::Particles;
use crate::solver::diagnostics::CriteriaTracker;
use crate::solver::relax::{ExactSum, NodeMomentum};
use crate::solver::stage::{DtLimit, Stage, StageError, State};
use std::ops::Range;
use std::rc::Rc;

/// What the deposition needs from a distributed state.
pub trait Spread {
    /// The rank's grid: its box of the whole grid (`Block::grid`).
    fn grid(&self) -> &Grid;
    /// Every rank's own cells and box, whole-grid indices.
    fn layout(&self) -> super::deposit::Layout;
    /// Whether particle `i` of the rank's store is its own (not a ghost copy).
    fn is_own(&self, i: usize) -> bool;
    /// Sum over the ranks, in rank order.
    fn sum(&self, x: f64) -> f64;
}

/// The own particles of the rank's store: index runs (ascending) once the store is sorted
/// by cell (after the first step), else a mask by the cell of the particle's centre.
enum Own {
    Runs(Vec<Range<usize>>),
    Mask(Vec<bool>),
}

/// A rank's part of the distributed state and its hydro stage.
pub struct Distributed {
    comm: Rc<dyn Comm>,
    halo: BlockHalo,
    /// The rank's grid: its box's cells `glo..ghi` (own and ghost) in the whole grid's
    /// coordinates (`Block::grid`).
    lg: Grid,
    /// The whole grid.
    whole: Grid,
    hydro: HydroStage,
    own: Own,
    /// The state is distributed now (between `scatter` and `gather`).
    pub active: bool,
}

/// The block decomposition of a grid's dynamic phase on `ranks` ranks (the reason when
/// there is none): `block::dims` (the fewest ghost cells, or `FPIC_BLOCKS`), every cut
/// axis non-periodic with blocks of at least `HALO_GHOST` + 1 cells.
pub fn plan_dims(grid: &Grid, ranks: usize) -> Result<[usize; 3], String> {
    block::dims(grid, ranks)
}

/// Whether a grid's dynamic phase can run on a distributed state on `ranks` ranks (the
/// reason when not).
pub fn plan(grid: &Grid, ranks: usize) -> Result<(), String> {
    plan_dims(grid, ranks).map(|_| ())
}

/// Whether the cell (i, j, k) of `g` lies in region `r` (whole-grid indices).
fn inside(r: &Region, c: [usize; 3]) -> bool {
    (0..3).all(|a| r[a].contains(&c[a]))
}

impl Distributed {
    /// The distributed state of the calling rank when the run is under mpirun with more
    /// than one rank and `plan` allows it; `make(grid)` builds a hydro stage. An
    /// `FPIC_BLOCKS` that does not fit the grid is an error.
    pub fn for_run(grid: &Grid, make: impl Fn(&Grid) -> Result<HydroStage, String>) -> Result<Option<Distributed>, String> {
        let comm = world();
        if comm.size() == 1 {
            return Ok(None);
        }
        let dims = match plan_dims(grid, comm.size()) {
            Ok(d) => d,
            Err(e) if std::env::var("FPIC_BLOCKS").is_ok_and(|v| !v.trim().is_empty()) => return Err(e),
            Err(_) => return Ok(None),
        };
        let halo = BlockHalo::new(grid, dims, comm.rank())?;
        let lg = halo.block.grid(grid);
        let mut hydro = make(&lg)?;
        hydro.set_whole_rows(grid.n[1]);
        Ok(Some(Distributed { comm, halo, lg, whole: grid.clone(), hydro, own: Own::Mask(vec![]), active: false }))
    }

    /// The cells of the rank's box that hold particles (own and ghost layers), whole-grid
    /// ranges.
    pub fn box_cells(&self) -> Region {
        self.halo.block.filled()
    }

    /// The decomposition (px, py, pz).
    pub fn dims(&self) -> [usize; 3] {
        self.halo.blocks.dims
    }

    /// Bytes sent per exchange so far (mean), by phase x, y, z, and the exchanges.
    pub fn traffic(&self) -> ([f64; 3], u64) {
        let n = self.halo.exchanges.max(1) as f64;
        (self.halo.sent_by_axis.map(|b| b as f64 / n), self.halo.exchanges)
    }

    /// Keep of the replicated `st.particles` only the rank's box with its ghost layers.
    /// `whole_cs`: the per-cell ranges of the whole grid's last remap (empty before the
    /// first), which the rank's first remap continues from as one rank's does.
    pub fn scatter(&mut self, st: &mut State, whole_cs: &[u32]) {
        let g = &st.grid;
        let b = self.halo.block;
        let filled = b.filled();
        let own = b.own();
        let mut local = Particles::default();
        if whole_cs.len() == g.cells() + 1 {
            copy_runs(&st.particles, &block::runs(g, whole_cs, &filled), &mut local);
            let lg = &self.lg;
            let mut cs = Vec::with_capacity(lg.cells() + 1);
            let mut at = 0u32;
            for k in 0..lg.n[2] {
                for j in 0..lg.n[1] {
                    for i in 0..lg.n[0] {
                        cs.push(at);
                        let w = [i + b.glo[0], j + b.glo[1], k + b.glo[2]];
                        if inside(&filled, w) {
                            let q = g.idx(w[0], w[1], w[2]);
                            at += whole_cs[q + 1] - whole_cs[q];
                        }
                    }
                }
            }
            cs.push(at);
            self.own = Own::Runs(self.halo.own_runs(lg, &cs));
            self.hydro.set_cache(cs);
        } else {
            let p = &st.particles;
            let cell_of = |i: usize| -> [usize; 3] { std::array::from_fn(|a| (((p.x[a][i] - g.origin[a]) / g.dx[a]).floor().max(0.0) as usize).min(g.n[a] - 1)) };
            let keep: Vec<usize> = (0..p.len()).filter(|&i| inside(&filled, cell_of(i))).collect();
            let mut rs: Vec<Range<usize>> = Vec::new();
            for &i in &keep {
                match rs.last_mut() {
                    Some(r) if r.end == i => r.end = i + 1,
                    _ => rs.push(i..i + 1),
                }
            }
            copy_runs(p, &rs, &mut local);
            self.own = Own::Mask(keep.iter().map(|&i| inside(&own, cell_of(i))).collect());
            self.hydro.set_cache(Vec::new());
        }
        st.particles = local;
        // the specific energy deposited per cell is kept on the box grid from now on
        if let Some(d) = st.deposited_per_cell.as_mut().filter(|d| d.len() == self.whole.cells()) {
            *d = self.to_box(d, 1);
        }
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
        self.own = Own::Runs(self.halo.own_runs(&self.lg, &cs));
        self.hydro.set_cache(cs);
        Ok(())
    }

    /// The between-pulse relaxation's modes on the rank's hydro (`solver::relax`): pseudo
    /// time, and the node velocities carried from step to step with the sums over its own
    /// cells and nodes only (`NodeMomentum::count_own`); off again with `on` false.
    /// Returns whether the node velocities are carried.
    pub fn set_relaxation(&mut self, on: bool) -> bool {
        self.hydro.set_pseudo_time(on);
        let nodal = self.hydro.carry_node_velocities(on);
        if let Some(c) = self.hydro.carried_nodes().filter(|_| on) {
            c.count_own(&self.lg, self.halo.block.own_local());
        }
        nodal
    }

    /// The node velocities the rank's hydro carries (`set_relaxation`).
    pub fn carried_nodes(&mut self) -> Option<&mut NodeMomentum> {
        self.hydro.carried_nodes()
    }

    /// A step's outcome agreed by every rank: a violation or a failure on any rank is one
    /// on every rank (a failure wins), so that all accept it or all retry.
    pub fn agree(&self, r: Result<(), StageError>, time: f64) -> Result<(), StageError> {
        let [bad, fatal] = super::any(&*self.comm, [r.is_err(), matches!(r, Err(StageError::Fatal(_)))]);
        match r {
            Err(StageError::Fatal(m)) => Err(StageError::Fatal(m)),
            _ if fatal => Err(StageError::Fatal("a step failed on another rank".into())),
            Err(v) => Err(v),
            Ok(()) if bad => Err(StageError::Violation { what: "a violation on another rank".into(), particle: usize::MAX, cell: None, time, state: String::new() }),
            Ok(()) => Ok(()),
        }
    }

    /// One step of the relaxation on the rank's box: the hydro (`run_hydro`, with the
    /// carried node velocities of `set_relaxation`), then `others` (acting per particle
    /// on the store), agreed by every rank (`agree`); an accepted step refreshes the
    /// ghost particles (`exchange`) and the ghost node velocities (`exchange_nodes`).
    pub fn relax_step(&mut self, st: &mut State, others: &mut [&mut dyn Stage], dt: f64) -> Result<(), StageError> {
        let r = self.run_hydro(st, dt).and_then(|()| others.iter_mut().try_for_each(|s| s.run(st, dt)));
        self.agree(r, st.time)?;
        self.exchange(st).map_err(StageError::Fatal)?;
        self.exchange_nodes().map_err(StageError::Fatal)
    }

    /// The nodes of rank `r`'s box grid along `a` (whole-grid node indices) and its own
    /// ones: a node is own on the rank whose own cells [lo, hi) hold its index, the top
    /// node of the whole grid on the last box (`NodeMomentum::count_own`).
    fn node_ranges(&self, r: usize, a: usize) -> (Range<usize>, Range<usize>) {
        let b = &self.halo.blocks.blocks[r];
        let top = self.whole.n[a];
        (b.glo[a]..b.ghi[a] + 1, b.lo[a]..if b.hi[a] == top { top + 1 } else { b.hi[a] })
    }

    /// The nodes (in the rank's box grid's node indices) that phase `a` of the node
    /// exchange sends to the lower (`side` 0) or upper (1) neighbour along `a`, or
    /// receives from it (`recv`): along `a` the rank's own nodes the neighbour's box holds
    /// (send) or the neighbour's own nodes the rank's box holds (receive); along the axes
    /// exchanged before every node of the box, along the later ones the own nodes (as
    /// `Blocks::region` does with cells). The neighbour's box has the same ranges along
    /// the other axes, so both sides walk the same nodes in the same order.
    fn node_region(&self, a: usize, side: usize, recv: bool) -> Option<Region> {
        let me = self.halo.rank;
        let nb = self.halo.blocks.neighbours(me, a)[side]?;
        let glo = self.halo.block.glo;
        let cut = |x: Range<usize>, y: Range<usize>| x.start.max(y.start)..x.end.min(y.end).max(x.start.max(y.start));
        Some(std::array::from_fn(|b| {
            let (all, own) = self.node_ranges(me, b);
            let r = match b.cmp(&a) {
                std::cmp::Ordering::Less => all,
                std::cmp::Ordering::Greater => own,
                std::cmp::Ordering::Equal => {
                    let (nb_all, nb_own) = self.node_ranges(nb, a);
                    if recv {
                        cut(all, nb_own)
                    } else {
                        cut(nb_all, own)
                    }
                }
            };
            r.start - glo[b]..r.end - glo[b]
        }))
    }

    /// Refresh the carried node velocities of the ghost nodes of the rank's box grid from
    /// their owners after a step (the forces at the ghost nodes near the box's outer faces
    /// miss the particles beyond it): three phases x, y, z with the two neighbours along
    /// each axis, the ghosts received along the earlier axes passed on (edges and
    /// corners). 24 bytes a node. The kinematic masses and the last forces the sums use
    /// are read at own nodes only and are not exchanged. Nothing to do before the first
    /// step or without carried velocities.
    pub fn exchange_nodes(&mut self) -> Result<(), String> {
        let lg = self.lg.clone();
        let regions: Vec<[[Option<Region>; 2]; 2]> = (0..3).map(|a| [0, 1].map(|side| [false, true].map(|recv| self.node_region(a, side, recv)))).collect();
        let comm = self.comm.clone();
        let Some(c) = self.hydro.carried_nodes().filter(|c| !c.u.is_empty()) else { return Ok(()) };
        if c.u.len() != lg.nodes() {
            return Err(format!("distributed state: {} carried node velocities for {} nodes", c.u.len(), lg.nodes()));
        }
        let nodes = |r: &Region| -> Vec<usize> {
            let mut v = Vec::with_capacity(r.iter().map(|x| x.len()).product());
            for k in r[2].clone() {
                for j in r[1].clone() {
                    v.extend(r[0].clone().map(|i| lg.node_idx(i, j, k)));
                }
            }
            v
        };
        for (a, reg) in regions.iter().enumerate() {
            let [lower, upper] = self.halo.blocks.neighbours(self.halo.rank, a);
            if lower.is_none() && upper.is_none() {
                continue;
            }
            let pack = |side: usize| -> Vec<u8> { reg[side][0].as_ref().map_or(Vec::new(), |r| nodes(r).into_iter().flat_map(|q| c.u[q]).flat_map(f64::to_le_bytes).collect()) };
            let (to_lower, to_upper) = (pack(0), pack(1));
            let (mut from_lower, mut from_upper) = (Vec::new(), Vec::new());
            comm.neighbour_exchange(lower, &to_lower, upper, &to_upper, &mut from_lower, &mut from_upper);
            for (side, msg) in [(0, &from_lower), (1, &from_upper)] {
                let Some(r) = &reg[side][1] else { continue };
                let at = nodes(r);
                if msg.len() != 24 * at.len() {
                    return Err(format!("distributed state: node message of {} bytes along {} for {} nodes", msg.len(), ["x", "y", "z"][a], at.len()));
                }
                for (q, v) in at.into_iter().zip(msg.chunks_exact(24)) {
                    c.u[q] = std::array::from_fn(|k| f64::from_le_bytes(v[8 * k..8 * k + 8].try_into().unwrap_or([0; 8])));
                }
            }
        }
        Ok(())
    }

    /// The ranks' exact sums added (every rank gets the same sums, those of one rank).
    pub fn sum_exact(&self, v: &mut [ExactSum]) {
        let mine: Vec<u8> = v.iter().flat_map(|s| s.to_bytes()).collect();
        let all = self.comm.all_gather_bytes(&mine);
        let n = v.len().max(1);
        for (k, s) in v.iter_mut().enumerate() {
            *s = ExactSum::default();
            for b in &all {
                let w = b.len() / n;
                // a malformed message makes the sum NaN on every rank
                s.merge(&b.get(k * w..(k + 1) * w).and_then(ExactSum::from_bytes).unwrap_or_else(|| {
                    let mut bad = ExactSum::default();
                    bad.add(f64::NAN);
                    bad
                }));
            }
        }
    }

    /// Minimum over the ranks (every rank gets the same).
    pub fn min(&self, x: f64) -> f64 {
        self.comm.min(x)
    }

    /// Every rank's own particles in the one-rank order (by cell of the whole grid) on
    /// every rank, and the whole grid's per-cell ranges (the cache of the replicated
    /// hydro). The per-cell counts of the own cells are all-gathered first (4 bytes a
    /// cell), which places every rank's particles in the whole store; then the particles
    /// are streamed: the ranks broadcast their own particles in turn and each message is
    /// decoded into the whole store and dropped, so a rank holds the whole store and one
    /// rank's message at once. `release`: the rank's store `p` is emptied after packing
    /// (the end of a phase), else kept (a checkpoint).
    pub fn gather(&self, p: &mut Particles, release: bool) -> Result<(Particles, Vec<u32>), String> {
        self.gather_to(p, release, false)
    }

    /// [`Distributed::gather`] onto rank 0 only (the outputs, a checkpoint): the other
    /// ranks send their own particles to it in turn (point to point) and get an empty
    /// store and no ranges back, so no rank but the writer ever holds the whole store.
    pub fn gather_root(&self, p: &mut Particles, release: bool) -> Result<(Particles, Vec<u32>), String> {
        self.gather_to(p, release, true)
    }

    fn gather_to(&self, p: &mut Particles, release: bool, root_only: bool) -> Result<(Particles, Vec<u32>), String> {
        let cs = self.hydro.cell_start();
        if cs.len() != self.lg.cells() + 1 {
            return Err("distributed state: gathered before its first step".into());
        }
        let g = &self.whole;
        let blocks = &self.halo.blocks.blocks;
        let mut mine = Vec::new();
        block::pack(&mut mine, p, &self.lg, cs, &self.halo.block.own_local());
        let like = p.clone_shape();
        if release {
            *p = p.clone_shape();
        }
        let my_cells = block::volume(&self.halo.block.own());
        // the own cells' particle counts: to every rank, or to rank 0 only (point to
        // point, before the particles), so that no other rank holds 4 bytes a whole-grid cell
        let all = if !root_only {
            self.comm.all_gather_bytes(&mine[..4 * my_cells])
        } else if self.comm.rank() != 0 {
            self.comm.exchange_bytes(Some(0), &mine[..4 * my_cells], None);
            self.comm.exchange_bytes(Some(0), &mine, None);
            return Ok((like.clone_shape(), Vec::new()));
        } else {
            let mut all = vec![mine[..4 * my_cells].to_vec()];
            for r in 1..self.comm.size() {
                all.push(self.comm.exchange_bytes(None, &[], Some(r)));
            }
            all
        };
        // per-cell counts of the whole grid, then its ranges
        let mut n = vec![0u32; g.cells()];
        for (r, b) in blocks.iter().enumerate() {
            let msg = all.get(r).map_or(&[][..], |m| &m[..]);
            if msg.len() != 4 * block::volume(&b.own()) {
                return Err(format!("distributed state: rank {r} sent the counts of {} cells, owns {}", msg.len() / 4, block::volume(&b.own())));
            }
            let mut it = block::counts(msg, msg.len() / 4);
            for row in block::rows(g, &b.own()) {
                for c in row {
                    n[c] = it.next().unwrap_or(0);
                }
            }
        }
        let mut wcs = Vec::with_capacity(g.cells() + 1);
        let mut at = 0u64;
        for &k in &n {
            wcs.push(at as u32);
            at += u64::from(k);
        }
        if at > u64::from(u32::MAX / 2) {
            return Err("distributed state: too many particles to gather".into());
        }
        wcs.push(at as u32);
        drop(n);
        let total = at as usize;
        let me = self.comm.rank();
        let mut whole = Halo::store_of(&like, total);
        for (r, b) in blocks.iter().enumerate() {
            let cells = block::volume(&b.own());
            let mut msg = if r == me { std::mem::take(&mut mine) } else { Vec::new() };
            if !root_only {
                self.comm.broadcast_bytes(r, &mut msg);
            } else if r != me {
                msg = self.comm.exchange_bytes(None, &[], Some(r));
            }
            let np = block::message_particles(&msg, cells, &like)?;
            let dst: Vec<Range<usize>> = block::rows(g, &b.own()).map(|c| wcs[c.start] as usize..wcs[c.end] as usize).collect();
            if dst.iter().map(|x| x.len()).sum::<usize>() != np {
                return Err(format!("distributed state: rank {r} sent {np} particles, announced otherwise"));
            }
            block::decode_into(&msg, cells, np, &mut whole, &dst);
        }
        Ok((whole, wcs))
    }

    /// Every rank's tracker folded in rank order (each observed its store: own particles
    /// and ghost copies), on every rank. The fatigue cells (`criteria.endurance_limit`:
    /// per cell of the rank's box grid) are not sent: the merged tracker keeps the rank's
    /// own, whose own cells hold one rank's extremes (the worst amplitude is merged).
    pub fn merged_criteria(&self, c: &mut CriteriaTracker, s: &crate::scene::Scene) -> Result<CriteriaTracker, String> {
        let fatigue = c.take_fatigue();
        let bytes = serde_json::to_vec(&*c).map_err(|e| e.to_string());
        c.put_fatigue(fatigue.clone());
        let all = self.comm.all_gather_bytes(&bytes?);
        let parse = |b: &[u8]| serde_json::from_slice::<CriteriaTracker>(b).map_err(|e| format!("criteria of a rank: {e}"));
        let mut out = parse(&all[0])?;
        for b in &all[1..] {
            out.merge(&parse(b)?);
        }
        out.attach(s);
        out.put_fatigue(fatigue);
        Ok(out)
    }

    /// The fatigue cells of every body from the ranks' own cells onto rank 0's whole grid
    /// (for a checkpoint; None on the other ranks). Every rank must call it.
    pub fn gathered_fatigue(&self, c: &CriteriaTracker) -> Result<Option<Vec<(Vec<f64>, Vec<f64>)>>, String> {
        let nb = self.comm.max(c.fatigue_bodies() as f64) as usize;
        let zeros = vec![0.0; self.lg.cells()];
        let mut out = Vec::new();
        for b in 0..nb {
            let (hi, lo) = c.fatigue_cells(b).unwrap_or((&zeros, &zeros));
            let (hi, lo) = (self.gather_cells_root(hi, 1)?, self.gather_cells_root(lo, 1)?);
            if let (Some(hi), Some(lo)) = (hi, lo) {
                out.push((hi, lo));
            }
        }
        Ok(self.comm.is_root().then_some(out))
    }

    /// A whole-grid cell field (`ncomp` values a cell) cut to the rank's box grid
    /// (`Spread::grid`: own cells, ghost layers and padding, all cells of the whole grid).
    pub fn to_box(&self, v: &[f64], ncomp: usize) -> Vec<f64> {
        let b = &self.halo.block;
        let boxed: Region = std::array::from_fn(|a| b.glo[a]..b.ghi[a]);
        let mut out = Vec::with_capacity(self.lg.cells() * ncomp);
        for row in block::rows(&self.whole, &boxed) {
            out.extend_from_slice(&v[row.start * ncomp..row.end * ncomp]);
        }
        out
    }

    /// The own cells of a cell field on every rank's box grid (`ncomp` values a cell) onto
    /// rank 0's whole-grid field: the other ranks send theirs to it in turn, point to
    /// point, and get None, so no rank but the writer holds a whole-grid field. Every rank
    /// must call it.
    pub fn gather_cells_root(&self, v: &[f64], ncomp: usize) -> Result<Option<Vec<f64>>, String> {
        if v.len() != ncomp * self.lg.cells() {
            return Err(format!("distributed state: a cell field of {} values for {} box cells of {ncomp}", v.len(), self.lg.cells()));
        }
        let own_local = self.halo.block.own_local();
        if self.comm.rank() != 0 {
            self.comm.exchange_bytes(Some(0), &pack_cells(&self.lg, &own_local, v, ncomp), None);
            return Ok(None);
        }
        let g = &self.whole;
        let mut out = vec![0.0; g.cells() * ncomp];
        for (row, dst) in block::rows(&self.lg, &own_local).zip(block::rows(g, &self.halo.block.own())) {
            out[dst.start * ncomp..dst.end * ncomp].copy_from_slice(&v[row.start * ncomp..row.end * ncomp]);
        }
        for (r, b) in self.halo.blocks.blocks.iter().enumerate().skip(1) {
            let msg = self.comm.exchange_bytes(None, &[], Some(r));
            unpack_cells(g, &b.own(), &msg, &mut out, ncomp).map_err(|want| format!("distributed state: rank {r} sent a cell field of {} bytes, expected {want}", msg.len()))?;
        }
        Ok(Some(out))
    }

    /// The largest value of a box-grid cell field (one value a cell) over the own cells
    /// of every rank (−∞ when there are none): the whole grid's maximum, on every rank.
    pub fn own_cells_max(&self, v: &[f64]) -> f64 {
        let mut m = f64::NEG_INFINITY;
        for row in block::rows(&self.lg, &self.halo.block.own_local()) {
            m = v[row].iter().fold(m, |a, &b| a.max(b));
        }
        let mut x = [m];
        self.maxes(&mut x);
        x[0]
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

    /// The rank's communicator.
    pub fn comm(&self) -> &dyn Comm {
        &*self.comm
    }

    /// The rank's own cells in whole-grid indices, and in its grid's (`Spread::grid`).
    pub fn own_cells(&self) -> (Region, Region) {
        (self.halo.block.own(), self.halo.block.own_local())
    }

    /// Fill the ghost cells of a cell field on the rank's grid (`ncomp` values a cell,
    /// cells in the grid's order) from their owners, as `BlockHalo::exchange` does the
    /// particles: phases x, y, z with the two neighbours along the axis
    /// (`Blocks::region`: along the axes exchanged before, every cell of the box, so
    /// edges and corners come with the faces; 8 ncomp bytes a cell). The own cells and
    /// the z padding layer are left as they are. Every rank must call it.
    pub fn exchange_cells(&self, v: &mut [f64], ncomp: usize) -> Result<(), String> {
        let lg = &self.lg;
        if v.len() != ncomp * lg.cells() {
            return Err(format!("distributed state: a cell field of {} values for {} cells of {ncomp}", v.len(), lg.cells()));
        }
        let (blocks, r) = (&self.halo.blocks, self.halo.rank);
        let (mut from_lower, mut from_upper) = (Vec::new(), Vec::new());
        for a in 0..3 {
            let [lower, upper] = blocks.neighbours(r, a);
            if lower.is_none() && upper.is_none() {
                continue;
            }
            let [to_lower, to_upper] = std::array::from_fn(|side| blocks.region(r, a, side, false).map_or_else(Vec::new, |reg| pack_cells(lg, &reg, v, ncomp)));
            self.comm.neighbour_exchange(lower, &to_lower, upper, &to_upper, &mut from_lower, &mut from_upper);
            for (side, msg) in [(0, &from_lower), (1, &from_upper)] {
                let Some(reg) = blocks.region(r, a, side, true) else { continue };
                unpack_cells(lg, &reg, msg, v, ncomp).map_err(|want| format!("distributed state: a cell halo message of {} bytes from the {} neighbour along {}, expected {want}", msg.len(), ["lower", "upper"][side], ["x", "y", "z"][a]))?;
            }
        }
        Ok(())
    }

    /// Bytes of the rank's particle store (its allocated fields).
    pub fn store_bytes(p: &Particles) -> usize {
        p.mass.capacity() * 8 * (15 + p.strength.as_ref().map_or(0, |_| 7) + p.damage.as_ref().map_or(0, |_| 2)) + p.body.capacity() * 4 + p.damage.as_ref().map_or(0, |d| d.fractured.capacity())
    }
}

/// The cells of region `r` of a cell field `v` on grid `g` (`ncomp` values a cell), row by
/// row in the grid's order, as little-endian bytes (8 a value).
fn pack_cells(g: &Grid, r: &Region, v: &[f64], ncomp: usize) -> Vec<u8> {
    let mut b = Vec::with_capacity(8 * ncomp * block::volume(r));
    for row in block::rows(g, r) {
        for x in &v[row.start * ncomp..row.end * ncomp] {
            b.extend_from_slice(&x.to_le_bytes());
        }
    }
    b
}

/// A [`pack_cells`] message of region `r` written into `v`; Err(the expected length) if
/// it does not hold exactly those cells.
fn unpack_cells(g: &Grid, r: &Region, msg: &[u8], v: &mut [f64], ncomp: usize) -> Result<(), usize> {
    let want = 8 * ncomp * block::volume(r);
    if msg.len() != want {
        return Err(want);
    }
    let mut it = msg.chunks_exact(8).map(|c| f64::from_le_bytes(c.try_into().unwrap_or([0; 8])));
    for row in block::rows(g, r) {
        for x in &mut v[row.start * ncomp..row.end * ncomp] {
            *x = it.next().unwrap_or(f64::NAN);
        }
    }
    Ok(())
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
    fn grid(&self) -> &Grid {
        &self.lg
    }
    fn layout(&self) -> super::deposit::Layout {
        let bs = &self.halo.blocks.blocks;
        super::deposit::Layout { rank: self.comm.rank(), own: bs.iter().map(|b| b.own()).collect(), boxes: bs.iter().map(|b| std::array::from_fn(|a| b.glo[a]..b.ghi[a])).collect() }
    }
    fn is_own(&self, i: usize) -> bool {
        match &self.own {
            Own::Runs(r) => {
                let k = r.partition_point(|x| x.end <= i);
                r.get(k).is_some_and(|x| x.contains(&i))
            }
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

/// Bytes per cell of a rank's box in the deposition (`parallel::deposit`): the cell matter
/// (mass, density, material: 18), the J per cell of the step (8) and the quanta received
/// (8, during the step); the window of its rays adds 18 per window cell.
const DEPOSITION_CELL_BYTES: usize = 34;

/// Bytes of a hydro stage's grid-sized arrays on `g`: the node records and clip flags, the
/// per-cell particle ranges and the remap's spare ones.
fn grid_bytes(g: &Grid) -> usize {
    g.nodes() * (std::mem::size_of::<crate::hydro::Node>() + 1) + 8 * (g.cells() + 1)
}

/// Text for `fpic check --ranks N`: the block decomposition of the dynamic phases on
/// `ranks` ranks — per rank its box, its own particles and ghost copies, the bytes of its
/// particle store and box grid and of its halo messages per step (by phase x, y, z), from
/// the initial particles per cell `n` of the whole grid — and the same totals for every
/// other valid factorisation; or why the state stays replicated.
pub fn describe(grid: &Grid, ranks: usize, n: &[u32], strength: bool, damage: bool) -> String {
    let dims = match plan_dims(grid, ranks) {
        Ok(d) => d,
        Err(why) => return format!("#   dynamic phase: replicated state on every rank ({why})\n"),
    };
    let (pb, mb) = particle_bytes(strength, damage);
    let total: usize = n.iter().map(|&k| k as usize).sum();
    let mib = |n: usize| n as f64 / 1048576.0;
    let in_region = |r: &Region| -> usize { block::rows(grid, r).map(|c| n[c].iter().map(|&k| k as usize).sum::<usize>()).sum() };
    let overridden = std::env::var("FPIC_BLOCKS").is_ok_and(|v| !v.trim().is_empty());
    let mut s = format!(
        "#   dynamic phase: distributed state (parallel::dist), {} x {} x {} blocks ({}) with {} ghost layers on each side with a neighbour; one rank holds {total} particles, {:.2} MiB\n",
        dims[0],
        dims[1],
        dims[2],
        if overridden { "set by FPIC_BLOCKS" } else { "the fewest ghost cells; FPIC_BLOCKS=PXxPYxPZ overrides" },
        super::slab::HALO_GHOST,
        mib(total * pb)
    );
    let blocks = block::Blocks::new(grid, dims, super::slab::HALO_GHOST);
    let (mut largest, mut largest_grid, mut out_total, mut out_max, mut largest_box) = (0, 0, 0, 0, 0);
    for (r, b) in blocks.blocks.iter().enumerate() {
        let own = in_region(&b.own());
        let ghosts = in_region(&b.filled()) - own;
        largest = largest.max((own + ghosts) * pb);
        let gb = grid_bytes(&b.grid(grid));
        largest_box = largest_box.max(b.grid(grid).cells());
        largest_grid = largest_grid.max(gb);
        let t = block::traffic(grid, &blocks, r, n, mb);
        let out: usize = t.iter().sum();
        out_total += out;
        out_max = out_max.max(out);
        let rg = |x: &Region| format!("x {}..{} y {}..{} z {}..{}", x[0].start, x[0].end, x[1].start, x[1].end, x[2].start, x[2].end);
        s += &format!(
            "#     rank {r:>4} {:?}: own cells {}, with ghosts {}: {own} own particles + {ghosts} ghost copies, {:.2} MiB; box grid {:.2} MiB of node arrays and cell ranges; halo messages out per step {:.3} MiB (x {:.3}, y {:.3}, z {:.3})\n",
            b.coords,
            rg(&b.own()),
            rg(&b.filled()),
            mib((own + ghosts) * pb),
            mib(gb),
            mib(out),
            mib(t[0]),
            mib(t[1]),
            mib(t[2])
        );
    }
    s += &format!("#     ghost traffic per step: {:.3} MiB sent in all, {:.3} MiB by the busiest rank; {} ghost cells in all\n", mib(out_total), mib(out_max), block::total_ghost_cells(grid, dims));
    s += &format!("#     largest rank: store {:.2} MiB = {:.0}% of one rank's, box grid {:.2} MiB = {:.0}% of one rank's (at the start; the stepper keeps a backup copy of the store); deposition {:.2} MiB on the box (cell matter, field and quanta) plus its rays' window (the cells they cross: the rays banded by transverse column, 1/P of them per rank) instead of {:.2} MiB of whole-grid arrays\n", mib(largest), 100.0 * largest as f64 / (total * pb).max(1) as f64, mib(largest_grid), 100.0 * largest_grid as f64 / grid_bytes(grid).max(1) as f64, mib(largest_box * DEPOSITION_CELL_BYTES), mib(grid.cells() * DEPOSITION_CELL_BYTES));
    // the other factorisations, for comparison
    let r = ranks.max(1);
    for pz in (1..=r).rev().filter(|p| r % p == 0) {
        for py in (1..=r / pz).rev().filter(|p| (r / pz) % p == 0) {
            let d = [r / pz / py, py, pz];
            if d == dims || block::check_dims(grid, r, d).is_err() {
                continue;
            }
            let bl = block::Blocks::new(grid, d, super::slab::HALO_GHOST);
            let t: Vec<usize> = (0..r).map(|q| block::traffic(grid, &bl, q, n, mb).iter().sum()).collect();
            s += &format!("#     instead {} x {} x {}: {:.3} MiB sent per step in all, {:.3} MiB by the busiest rank; {} ghost cells\n", d[0], d[1], d[2], mib(t.iter().sum()), mib(t.iter().copied().max().unwrap_or(0)), block::total_ghost_cells(grid, d));
        }
    }
    s += "#     halo exchange in three phases (x, then y with the x ghosts, then z with the x and y ghosts); kept distributed across the pulses (between them the relaxation and the cooling run on the boxes); gathered onto rank 0 at the end of the run and for checkpoints (streamed: one rank's particles at a time)\n";
    s += if dims[0] * dims[1] > 1 {
        "#     the conduction runs on the same blocks (parallel::block_conduction: a partitioned sweep along every cut axis); between pulses on each rank's box, the own cells' changes sent to the neighbours' ghost cells\n"
    } else {
        "#     the conduction runs on z slabs (parallel::conduction: the z sweep partitioned); between pulses on each rank's box, the own cells' changes sent to the neighbours' ghost cells\n"
    };
    s
}
