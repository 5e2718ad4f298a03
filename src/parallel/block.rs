//! 3D Cartesian block decomposition of the distributed state (issue 9, METHOD.md §5): the
//! grid is cut into px × py × pz boxes of cells (`block_range` along each axis), rank
//! r = bx + px (by + py bz) owns box (bx, by, bz) and holds its particles plus
//! `HALO_GHOST` ghost layers of cells on each side that has a neighbour (faces, edges and
//! corners). z slabs are the case 1 × 1 × P.
//!
//! The rank's grid is its box with ghosts in the whole grid's coordinates (`Grid::slab`
//! along each axis: the whole grid's origin, the index of its first cell per axis in
//! `Grid::first`), so a cell coordinate (x − origin)/Δx − first is the bits of the whole
//! grid on every axis. A box starts at an even z layer (one empty padding layer below when
//! needed): the node scatter adds a z layer's particles in cell order and the even layers
//! before the odd ones, and a box keeps the whole grid's cell order (a box's cells are a
//! subsequence of it, in the same order), so each node gets the contributions of the same
//! particles in the same order as on one rank wherever x or y the box lies.
//!
//! The fast remap orders its sums as on the whole grid (`HydroStage::set_whole_rows`: its
//! bands of rows are the whole grid's) and keeps a deferred particle bit for bit whatever
//! its store index, so it gives the one-rank bits on any cut.
//!
//! Ghost depth: one step spoils the ghosts up to 4 layers in from a cut face without the
//! q limiter and 5 with it (measured layer by layer on the block test's scene at
//! 1 × 2 × 2): the remap 1 layer where apply_walls clips a box at the cut face of a wall
//! axis, then the node velocities, q (whose limiter reads the neighbour cells' strain: one
//! cell more), the node forces, the velocity update and, at floored nodes, the MUSL
//! re-scatter. With `HALO_GHOST` = 5 the limiter reaches the own layer next to a z cut
//! (the ignored test below).
//!
//! Halo exchange after every accepted step, in three phases: along x the own layers
//! nearest each x neighbour (y, z over the own cells), then along y including the
//! x ghosts just received, then along z including the x and y ghosts — edges and corners
//! come with the faces, and each phase talks to two neighbours only. Each phase rewrites
//! the store: the own cells kept, the received cells from the messages, the padding
//! layer emptied. A particle that moved into a neighbour's cells is there as that
//! neighbour's ghost copy and becomes its own (migration).
//!
//! Message: the per-cell counts of the region (4 bytes a cell, cells in the grid's order),
//! per particle body and material (2 + 2 bytes), the fracture flag with damage, then every
//! f64 field of the store (15 doubles for a gas, + 7 with strength, + 2 with damage): the
//! ghosts are exact copies, so per-cell quantities and maxima over the store are right on
//! the own cells.

use super::slab::{f64_fields, f64_fields_mut, HALO_GHOST};
use super::{block_range, Comm};
use crate::grid::{Boundary, Grid};
use crate::particles::Particles;
use std::ops::Range;

/// A box of cells in some grid's indices, per axis.
pub type Region = [Range<usize>; 3];

/// One rank's box in whole-grid cell indices: own cells `lo..hi`, its grid's cells
/// `glo..ghi` (own, ghosts and the z padding layer).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Block {
    pub coords: [usize; 3],
    pub lo: [usize; 3],
    pub hi: [usize; 3],
    pub glo: [usize; 3],
    pub ghi: [usize; 3],
    ghost: usize,
}

impl Block {
    /// Box `coords` of the decomposition `dims` of `grid` with `ghost` layers (non-periodic
    /// cut axes; see `check_dims`).
    pub fn new(grid: &Grid, dims: [usize; 3], coords: [usize; 3], ghost: usize) -> Block {
        let (mut lo, mut hi, mut glo, mut ghi) = ([0; 3], [0; 3], [0; 3], [0; 3]);
        for a in 0..3 {
            let (l, h) = block_range(grid.n[a], dims[a], coords[a]);
            lo[a] = l;
            hi[a] = h;
            glo[a] = l.saturating_sub(ghost);
            if a == 2 && glo[a] % 2 == 1 {
                glo[a] -= 1;
            }
            ghi[a] = (h + ghost).min(grid.n[a]);
        }
        Block { coords, lo, hi, glo, ghi, ghost }
    }
    /// The box's grid: cells `glo..ghi` of the whole grid in its coordinates.
    pub fn grid(&self, g: &Grid) -> Grid {
        let mut l = g.clone();
        for a in 0..3 {
            l = Grid::slab(&l, a, self.glo[a], self.ghi[a]);
        }
        l
    }
    /// Filled ghost layers below the own cells along `a` (the padding layer excluded).
    pub fn below(&self, a: usize) -> usize {
        (self.lo[a] - self.glo[a]).min(self.ghost)
    }
    /// Ghost layers above the own cells along `a`.
    pub fn above(&self, a: usize) -> usize {
        self.ghi[a] - self.hi[a]
    }
    /// Own cells in the box grid's indices.
    pub fn own_local(&self) -> Region {
        std::array::from_fn(|a| self.lo[a] - self.glo[a]..self.hi[a] - self.glo[a])
    }
    /// Own cells in whole-grid indices.
    pub fn own(&self) -> Region {
        std::array::from_fn(|a| self.lo[a]..self.hi[a])
    }
    /// Own and filled ghost cells in whole-grid indices.
    pub fn filled(&self) -> Region {
        std::array::from_fn(|a| self.lo[a] - self.below(a)..self.hi[a] + self.above(a))
    }
    /// Cells of the filled box that are not own.
    pub fn ghost_cells(&self) -> usize {
        volume(&self.filled()) - volume(&self.own())
    }
}

/// Cells of a region.
pub fn volume(r: &Region) -> usize {
    r.iter().map(|x| x.len()).product()
}

/// Ranges of linear cell indices of `g` of the rows (runs along x) of region `r`, in cell
/// order.
pub fn rows<'a>(g: &'a Grid, r: &'a Region) -> impl Iterator<Item = Range<usize>> + 'a {
    let (i0, nx) = (r[0].start, r[0].len());
    r[2].clone().flat_map(move |k| r[1].clone().map(move |j| g.idx(i0, j, k)..g.idx(i0, j, k) + nx)).filter(|x| !x.is_empty())
}

/// Particle index ranges of the cells of region `r` of a store sorted by cell with ranges
/// `cs` on `g`, in cell order, contiguous runs merged.
pub fn runs(g: &Grid, cs: &[u32], r: &Region) -> Vec<Range<usize>> {
    let mut out: Vec<Range<usize>> = Vec::new();
    for c in rows(g, r) {
        let q = cs[c.start] as usize..cs[c.end] as usize;
        match out.last_mut() {
            Some(l) if l.end == q.start => l.end = q.end,
            _ if q.is_empty() => {}
            _ => out.push(q),
        }
    }
    out.retain(|x| !x.is_empty());
    out
}

/// Parse a decomposition "PXxPYxPZ" (e.g. `2x2x1`).
pub fn parse_dims(s: &str) -> Result<[usize; 3], String> {
    let v: Vec<&str> = s.trim().split(['x', 'X', '×']).collect();
    let bad = || format!("FPIC_BLOCKS=`{s}`: expected PXxPYxPZ, e.g. 2x2x1");
    if v.len() != 3 {
        return Err(bad());
    }
    let mut d = [0usize; 3];
    for a in 0..3 {
        d[a] = v[a].trim().parse().map_err(|_| bad())?;
        if d[a] == 0 {
            return Err(bad());
        }
    }
    Ok(d)
}

/// Whether `dims` decomposes `grid` for `ranks` ranks: the product is the rank count, a
/// cut axis is not periodic (its wrap copies would be folded in another order) and each of
/// its boxes holds at least `HALO_GHOST` + 1 cells (a ghost region then needs one
/// neighbour only).
pub fn check_dims(grid: &Grid, ranks: usize, dims: [usize; 3]) -> Result<(), String> {
    if dims.iter().product::<usize>() != ranks {
        return Err(format!("{} x {} x {} blocks for {ranks} ranks", dims[0], dims[1], dims[2]));
    }
    for a in 0..3 {
        let ax = ["x", "y", "z"][a];
        if dims[a] > 1 && grid.boundary[a] == Boundary::Periodic {
            return Err(format!("{ax} is periodic and cannot be cut"));
        }
        if dims[a] > 1 && grid.n[a] / dims[a] < HALO_GHOST + 1 {
            return Err(format!("{} cells along {ax} make blocks thinner than {} layers for {} blocks", grid.n[a], HALO_GHOST + 1, dims[a]));
        }
    }
    Ok(())
}

/// Ghost cells of all ranks of the decomposition `dims` (the redundant cells each step
/// computes, and what the exchange refreshes).
pub fn total_ghost_cells(grid: &Grid, dims: [usize; 3]) -> usize {
    Blocks::new(grid, dims, HALO_GHOST).blocks.iter().map(|b| b.ghost_cells()).sum()
}

/// The decomposition chosen for `ranks` ranks: the valid one (`check_dims`) with the
/// fewest ghost cells over all ranks (like MPI_Dims_create, but weighed by the grid); a
/// tie goes to more blocks along z, then y (z slabs when equal). The environment variable
/// `FPIC_BLOCKS=PXxPYxPZ` overrides it (an error when it does not fit the grid).
pub fn dims(grid: &Grid, ranks: usize) -> Result<[usize; 3], String> {
    if let Ok(v) = std::env::var("FPIC_BLOCKS") {
        if !v.trim().is_empty() {
            let d = parse_dims(&v)?;
            check_dims(grid, ranks, d).map_err(|e| format!("FPIC_BLOCKS={v}: {e}"))?;
            return Ok(d);
        }
    }
    auto_dims(grid, ranks)
}

/// `dims` without the override: the valid factorisation with the fewest ghost cells, along
/// any axis (x and y cuts give the one-rank results since the remap is index-free and the
/// halo 6 layers deep, docs/mpi.md).
pub fn auto_dims(grid: &Grid, ranks: usize) -> Result<[usize; 3], String> {
    fewest_ghosts(grid, ranks, false)
}

/// The valid factorisation (`check_dims`; with `cut_z` only those with pz > 1) with the
/// fewest ghost cells over all ranks; a tie goes to more blocks along z, then y.
pub fn fewest_ghosts(grid: &Grid, ranks: usize, cut_z: bool) -> Result<[usize; 3], String> {
    let r = ranks.max(1);
    let mut best: Option<([usize; 3], usize)> = None;
    let mut why = String::from("no factorisation");
    for pz in (1..=r).rev().filter(|p| r % p == 0) {
        for py in (1..=r / pz).rev().filter(|p| (r / pz) % p == 0) {
            let d = [r / pz / py, py, pz];
            if cut_z && pz == 1 && r > 1 {
                continue;
            }
            if let Err(e) = check_dims(grid, r, d) {
                why = e;
                continue;
            }
            let c = total_ghost_cells(grid, d);
            if best.is_none_or(|b| c < b.1) {
                best = Some((d, c));
            }
        }
    }
    best.map(|b| b.0).ok_or_else(|| format!("no block decomposition for {r} ranks ({why})"))
}

/// The boxes of a decomposition, by rank.
#[derive(Clone, Debug)]
pub struct Blocks {
    pub dims: [usize; 3],
    pub blocks: Vec<Block>,
}

impl Blocks {
    pub fn new(grid: &Grid, dims: [usize; 3], ghost: usize) -> Blocks {
        let mut blocks = Vec::with_capacity(dims.iter().product());
        for bz in 0..dims[2] {
            for by in 0..dims[1] {
                for bx in 0..dims[0] {
                    blocks.push(Block::new(grid, dims, [bx, by, bz], ghost));
                }
            }
        }
        Blocks { dims, blocks }
    }
    /// Rank of the box at `coords`.
    pub fn rank(&self, c: [usize; 3]) -> usize {
        c[0] + self.dims[0] * (c[1] + self.dims[1] * c[2])
    }
    /// The lower and upper neighbour of rank `r` along `a` (None at a domain face).
    pub fn neighbours(&self, r: usize, a: usize) -> [Option<usize>; 2] {
        let c = self.blocks[r].coords;
        let at = |k: usize| {
            let mut x = c;
            x[a] = k;
            self.rank(x)
        };
        [(c[a] > 0).then(|| at(c[a] - 1)), (c[a] + 1 < self.dims[a]).then(|| at(c[a] + 1))]
    }
    /// The region (in rank `r`'s box grid) that phase `a` of the exchange sends to the
    /// lower (`side` 0) or upper (1) neighbour along `a`, or receives from it (`recv`):
    /// along `a` the own layers nearest it (send) or the ghost layers on that side
    /// (receive); along the axes exchanged before (b < a) every cell of the box (their
    /// ghosts are fresh); along the later ones the own cells. The neighbour's box has the
    /// same ranges along b ≠ a, so its region holds the same cells in the same order.
    pub fn region(&self, r: usize, a: usize, side: usize, recv: bool) -> Option<Region> {
        let nb = self.neighbours(r, a)[side]?;
        let me = &self.blocks[r];
        let o = me.own_local();
        let mut g: Region = std::array::from_fn(|b| if b < a { 0..me.ghi[b] - me.glo[b] } else { o[b].clone() });
        let k = match (recv, side) {
            (false, 0) => self.blocks[nb].above(a),
            (false, _) => self.blocks[nb].below(a),
            (true, 0) => me.below(a),
            (true, _) => me.above(a),
        };
        g[a] = match (recv, side) {
            (false, 0) => o[a].start..o[a].start + k,
            (false, _) => o[a].end - k..o[a].end,
            (true, 0) => o[a].start - k..o[a].start,
            (true, _) => o[a].end..o[a].end + k,
        };
        Some(g)
    }
}

/// Bytes per particle of a message for a store like `p`.
pub fn particle_message_bytes(p: &Particles) -> usize {
    4 + usize::from(p.damage.is_some()) + 8 * f64_fields(p).len()
}

/// Write into `b` the message of the particles of region `r` of a store sorted by cell
/// with ranges `cs` on `g` (see the module doc for the layout).
pub fn pack(b: &mut Vec<u8>, p: &Particles, g: &Grid, cs: &[u32], r: &Region) {
    let rs = runs(g, cs, r);
    let n: usize = rs.iter().map(|x| x.len()).sum();
    let cells = volume(r);
    let fields = f64_fields(p);
    b.clear();
    b.reserve(cells * 4 + n * particle_message_bytes(p));
    for c in rows(g, r) {
        for w in cs[c.start..=c.end].windows(2) {
            b.extend_from_slice(&(w[1] - w[0]).to_le_bytes());
        }
    }
    // cells of empty rows (nx = 0 cannot occur: a region row has ≥ 1 cell)
    for q in &rs {
        for i in q.clone() {
            b.extend_from_slice(&p.body[i].to_le_bytes());
            b.extend_from_slice(&p.material[i].to_le_bytes());
        }
    }
    if let Some(d) = &p.damage {
        for q in &rs {
            b.extend_from_slice(&d.fractured[q.clone()]);
        }
    }
    for v in fields {
        for q in &rs {
            for x in &v[q.clone()] {
                b.extend_from_slice(&x.to_le_bytes());
            }
        }
    }
}

/// The per-cell counts of a message of `cells` cells.
pub fn counts(b: &[u8], cells: usize) -> impl Iterator<Item = u32> + '_ {
    b[..(cells * 4).min(b.len())].chunks_exact(4).map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]))
}

/// Particles of a message of `cells` cells for a store like `p`; an error when its
/// length does not match its counts.
pub fn message_particles(b: &[u8], cells: usize, p: &Particles) -> Result<usize, String> {
    if b.len() < cells * 4 {
        return Err(format!("halo message of {} bytes for {cells} cells", b.len()));
    }
    let n: usize = counts(b, cells).map(|c| c as usize).sum();
    let want = cells * 4 + n * particle_message_bytes(p);
    if b.len() != want || n > u32::MAX as usize / 2 {
        return Err(format!("halo message of {} bytes, expected {want} for {cells} cells and {n} particles", b.len()));
    }
    Ok(n)
}

/// A copy into a new store: `len` particles from `src` (None: the old store, Some(m):
/// message m) starting at its particle `from`, to `to`.
#[derive(Clone, Copy)]
struct Op {
    src: Option<usize>,
    from: usize,
    to: usize,
    len: usize,
}

fn push_op(ops: &mut Vec<Op>, src: Option<usize>, from: usize, to: usize, len: usize) {
    if len == 0 {
        return;
    }
    match ops.last_mut() {
        Some(o) if o.src == src && o.from + o.len == from && o.to + o.len == to => o.len += len,
        _ => ops.push(Op { src, from, to, len }),
    }
}

/// Resize every field of `p` to `n` (new slots 0).
fn resize_store(p: &mut Particles, n: usize) {
    p.body.resize(n, 0);
    p.material.resize(n, 0);
    if let Some(d) = p.damage.as_mut() {
        d.fractured.resize(n, 0);
    }
    for v in f64_fields_mut(p) {
        v.resize(n, 0.0);
    }
}

/// Apply `ops` into `dst` (sized to hold them) from `old` and the messages `msgs` (each:
/// bytes, cells, particles).
fn apply_ops(dst: &mut Particles, old: &Particles, msgs: &[(&[u8], usize, usize)], ops: &[Op]) {
    let damage = old.damage.is_some();
    let f = |v: &[u8], at: usize| f64::from_le_bytes([v[at], v[at + 1], v[at + 2], v[at + 3], v[at + 4], v[at + 5], v[at + 6], v[at + 7]]);
    for o in ops {
        let (t, l) = (o.to, o.len);
        match o.src {
            None => {
                dst.body[t..t + l].copy_from_slice(&old.body[o.from..o.from + l]);
                dst.material[t..t + l].copy_from_slice(&old.material[o.from..o.from + l]);
                if let (Some(d), Some(s)) = (dst.damage.as_mut(), old.damage.as_ref()) {
                    d.fractured[t..t + l].copy_from_slice(&s.fractured[o.from..o.from + l]);
                }
            }
            Some(m) => {
                let (b, cells, _) = msgs[m];
                let at = cells * 4 + 4 * o.from;
                for (q, i) in (t..t + l).enumerate() {
                    let x = at + 4 * q;
                    dst.body[i] = u16::from_le_bytes([b[x], b[x + 1]]);
                    dst.material[i] = u16::from_le_bytes([b[x + 2], b[x + 3]]);
                }
                if let Some(d) = dst.damage.as_mut() {
                    let (_, _, n) = msgs[m];
                    let at = cells * 4 + 4 * n + o.from;
                    d.fractured[t..t + l].copy_from_slice(&b[at..at + l]);
                }
            }
        }
    }
    let src = f64_fields(old);
    for (k, (v, s)) in f64_fields_mut(dst).into_iter().zip(src).enumerate() {
        for o in ops {
            let (t, l) = (o.to, o.len);
            match o.src {
                None => v[t..t + l].copy_from_slice(&s[o.from..o.from + l]),
                Some(m) => {
                    let (b, cells, n) = msgs[m];
                    let base = cells * 4 + n * (4 + usize::from(damage)) + k * 8 * n + 8 * o.from;
                    for (q, x) in v[t..t + l].iter_mut().enumerate() {
                        *x = f(b, base + 8 * q);
                    }
                }
            }
        }
    }
}

/// Write the particles of a message of `cells` cells and `n` particles (checked by
/// `message_particles`) into `dst` at the index ranges `runs` (in message order).
pub fn decode_into(b: &[u8], cells: usize, n: usize, dst: &mut Particles, runs: &[Range<usize>]) {
    let mut ops = Vec::new();
    let mut from = 0;
    for r in runs {
        push_op(&mut ops, Some(0), from, r.start, r.len());
        from += r.len();
    }
    let shape = dst.clone_shape();
    apply_ops(dst, &shape, &[(b, cells, n)], &ops);
}

/// Bytes a rank of the decomposition sends per exchange, by phase x, y, z, for the
/// particles per cell `n` of the whole grid (`pb` bytes a particle in a message).
pub fn traffic(grid: &Grid, blocks: &Blocks, r: usize, n: &[u32], pb: usize) -> [usize; 3] {
    let b = &blocks.blocks[r];
    std::array::from_fn(|a| {
        (0..2)
            .filter_map(|side| blocks.region(r, a, side, false))
            .map(|reg| {
                let w: Region = std::array::from_fn(|q| reg[q].start + b.glo[q]..reg[q].end + b.glo[q]);
                let parts: usize = rows(grid, &w).map(|c| n[c].iter().map(|&k| k as usize).sum::<usize>()).sum();
                4 * volume(&w) + pb * parts
            })
            .sum()
    })
}

/// The exchange of a rank's box (see the module doc).
pub struct BlockHalo {
    pub blocks: Blocks,
    pub rank: usize,
    pub block: Block,
    /// Bytes sent and received by `exchange` so far, and sent per phase (x, y, z).
    pub sent: u64,
    pub received: u64,
    pub sent_by_axis: [u64; 3],
    /// Exchanges done.
    pub exchanges: u64,
    /// Message buffers (to lower, to upper, from lower, from upper) and the spare store
    /// a phase writes into (reused).
    bufs: [Vec<u8>; 4],
    spare: Particles,
}

impl BlockHalo {
    pub fn new(grid: &Grid, dims: [usize; 3], rank: usize) -> Result<BlockHalo, String> {
        check_dims(grid, dims.iter().product(), dims)?;
        let blocks = Blocks::new(grid, dims, HALO_GHOST);
        let block = *blocks.blocks.get(rank).ok_or_else(|| format!("rank {rank} of {} blocks", blocks.blocks.len()))?;
        Ok(BlockHalo { blocks, rank, block, sent: 0, received: 0, sent_by_axis: [0; 3], exchanges: 0, bufs: Default::default(), spare: Particles::default() })
    }

    /// Own particles (index runs, ascending) of a store on the box grid `lg` with ranges `cs`.
    pub fn own_runs(&self, lg: &Grid, cs: &[u32]) -> Vec<Range<usize>> {
        runs(lg, cs, &self.block.own_local())
    }

    /// The messages of phase `a` to the lower and the upper neighbour (empty without one).
    pub fn pack_phase(&self, a: usize, lg: &Grid, p: &Particles, cs: &[u32]) -> [Vec<u8>; 2] {
        std::array::from_fn(|side| {
            let mut b = Vec::new();
            if let Some(r) = self.blocks.region(self.rank, a, side, false) {
                pack(&mut b, p, lg, cs, &r);
            }
            b
        })
    }

    /// Write the messages of phase `a` from the lower and the upper neighbour into the
    /// store: its cells of the received regions replaced, every other cell kept but the
    /// z padding layer (emptied). Errors on a malformed message.
    pub fn unpack_phase(&mut self, a: usize, lg: &Grid, p: &mut Particles, cs: &mut Vec<u32>, msgs: [&[u8]; 2]) -> Result<(), String> {
        let regions: Vec<(usize, Region)> = (0..2).filter_map(|s| self.blocks.region(self.rank, a, s, true).map(|r| (s, r))).collect();
        let mut m: Vec<(&[u8], usize, usize)> = Vec::new();
        let mut which: Vec<(Region, usize)> = Vec::new();
        for (s, r) in regions {
            let cells = volume(&r);
            let n = message_particles(msgs[s], cells, p)?;
            which.push((r, m.len()));
            m.push((msgs[s], cells, n));
        }
        let pad = self.block.lo[2] - self.block.glo[2] > self.block.below(2);
        let [nx, ny, nz] = lg.n;
        if cs.len() != lg.cells() + 1 {
            return Err("block halo: no cell ranges".into());
        }
        let mut new_cs = Vec::with_capacity(cs.len());
        let mut ops: Vec<Op> = Vec::new();
        let mut at = 0usize;
        let mut read = vec![0usize; m.len()];
        let mut cnt: Vec<_> = m.iter().map(|&(b, cells, _)| counts(b, cells)).collect();
        for k in 0..nz {
            for j in 0..ny {
                for i in 0..nx {
                    let c = lg.idx(i, j, k);
                    new_cs.push(at as u32);
                    let src = which.iter().find(|(r, _)| r[0].contains(&i) && r[1].contains(&j) && r[2].contains(&k)).map(|x| x.1);
                    match src {
                        Some(q) => {
                            let n = cnt[q].next().unwrap_or(0) as usize;
                            push_op(&mut ops, Some(q), read[q], at, n);
                            read[q] += n;
                            at += n;
                        }
                        None if pad && k == 0 => {}
                        None => {
                            let (s, e) = (cs[c] as usize, cs[c + 1] as usize);
                            push_op(&mut ops, None, s, at, e - s);
                            at += e - s;
                        }
                    }
                }
            }
        }
        new_cs.push(at as u32);
        drop(cnt);
        let mut dst = std::mem::take(&mut self.spare);
        if dst.strength.is_some() != p.strength.is_some() || dst.damage.is_some() != p.damage.is_some() {
            dst = p.clone_shape();
        }
        resize_store(&mut dst, at);
        apply_ops(&mut dst, p, &m, &ops);
        self.spare = std::mem::replace(p, dst);
        *cs = new_cs;
        Ok(())
    }

    /// Refresh the ghosts after a step: the three phases x, y, z (each with the two
    /// neighbours along its axis, both directions at once).
    pub fn exchange(&mut self, comm: &dyn Comm, lg: &Grid, p: &mut Particles, cs: &mut Vec<u32>) -> Result<(), String> {
        for a in 0..3 {
            let [lower, upper] = self.blocks.neighbours(self.rank, a);
            if lower.is_none() && upper.is_none() {
                continue;
            }
            let [tl, tu] = self.pack_phase(a, lg, p, cs);
            let [_, _, fl, fu] = &mut self.bufs;
            comm.neighbour_exchange(lower, &tl, upper, &tu, fl, fu);
            let s = (tl.len() + tu.len()) as u64;
            self.sent += s;
            self.sent_by_axis[a] += s;
            self.received += (fl.len() + fu.len()) as u64;
            let (fl, fu) = (std::mem::take(fl), std::mem::take(fu));
            let r = self.unpack_phase(a, lg, p, cs, [&fl, &fu]);
            self.bufs[2] = fl;
            self.bufs[3] = fu;
            r?;
        }
        self.exchanges += 1;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hydro::{HydroParams, HydroStage};
    use crate::solver::stage::Stage;
    use crate::particles::init::{fill, CellInit};
    use crate::validate::hydro::gas;

    #[test]
    fn dims_choose_the_fewest_ghost_cells_and_respect_the_grid() {
        let mut g = Grid::new([0.0; 3], [1.0; 3], [20, 20, 53]);
        g.boundary = [Boundary::Free, Boundary::Free, Boundary::Wall];
        assert_eq!(auto_dims(&g, 4).unwrap(), [1, 1, 4]);
        assert!(total_ghost_cells(&g, [1, 1, 4]) < total_ghost_cells(&g, [2, 2, 1]));
        let g = Grid::new([0.0; 3], [1.0; 3], [64, 64, 64]);
        assert_eq!(auto_dims(&g, 8).unwrap(), [2, 2, 2]);
        let mut g = Grid::new([0.0; 3], [1.0; 3], [200, 2, 2]);
        g.boundary[1] = Boundary::Periodic;
        assert_eq!(fewest_ghosts(&g, 4, false).unwrap(), [4, 1, 1]);
        assert_eq!(auto_dims(&g, 4).unwrap(), [4, 1, 1], "sod is cut along its tube");
        assert!(check_dims(&g, 4, [2, 2, 1]).is_err());
        assert!(auto_dims(&Grid::new([0.0; 3], [1.0; 3], [5, 5, 5]), 2).is_err());
        assert_eq!(parse_dims("2x1x2").unwrap(), [2, 1, 2]);
        assert!(parse_dims("2x2").is_err() && parse_dims("0x1x4").is_err());
        // every cell is own on exactly one rank, and a box starts at an even z layer
        let g = Grid::new([0.0; 3], [1.0; 3], [13, 12, 17]);
        let b = Blocks::new(&g, [2, 2, 2], HALO_GHOST);
        let mut seen = vec![0u8; g.cells()];
        for x in &b.blocks {
            assert_eq!(x.glo[2] % 2, 0);
            for c in rows(&g, &x.own()) {
                c.for_each(|q| seen[q] += 1);
            }
        }
        assert!(seen.iter().all(|&s| s == 1));
    }

    /// A hot dense gas block releasing into vacuum off the cell faces (free surfaces,
    /// floored nodes, slivers, matter leaving through the free faces) with a discontinuity
    /// and a shear flow across the block faces, on `g` (a box of `whole` or the whole grid).
    fn fill_block(whole: &Grid, g: &Grid, st: &HydroStage) -> Particles {
        let l: [f64; 3] = std::array::from_fn(|a| whole.n[a] as f64 * whole.dx[a]);
        let filled = fill(g, &st.eos, |x| {
            let inside = x[0] > 0.13 && x[0] < l[0] - 0.09 && x[1] > 0.11 && x[1] < l[1] - 0.15 && x[2] > 0.07 && x[2] < l[2] - 0.11;
            let hot = (x[2] < 0.3 * l[2]) ^ (x[0] > 0.45 * l[0]) ^ (x[1] > 0.55 * l[1]);
            inside.then(|| CellInit { body: u16::from(x[0] > 0.5 * l[0]), material: 0, rho: if hot { 1.0 } else { 0.125 }, e_internal: if hot { 2.5 } else { 2.0 }, u: [0.2 * x[2], -0.1 * x[0], 0.3 * x[1]] })
        });
        // a box outside the matter is empty (fill errs on no particles only if it does)
        filled.unwrap_or_default()
    }

    /// The own particles of every box are the one-rank particles after each of 12 steps,
    /// on 2 × 2 × 1, 2 × 1 × 2, 1 × 2 × 2 and 1 × 1 × 2 boxes (the upper z box with the padding layer) with `HALO_GHOST` layers
    /// (free x and y faces, walls in z), without and with Christensen's q limiter; the
    /// exchange runs phase by phase over the ranks in process. Bit for bit (measured:
    /// every case below, 12 steps; the remap's order-dependent round-off of the module doc
    /// does not arise in this scene), but a z cut with another and the limiter (ignored test).
    #[test]
    fn halo_blocks_match_one_rank() {
        blocks_against_one_rank(&[([2, 2, 1], false), ([2, 1, 2], false), ([1, 2, 2], false), ([1, 1, 2], false), ([2, 2, 1], true)], true);
    }

    /// With the q limiter, a z cut together with an x or y cut: with 5 ghost layers 1 × 2 × 2
    /// boxes differed from one rank at step 1 by 7.4e-12 and 2 × 1 × 2 by 2.5e-13 (the
    /// limiter's neighbour-cell strain reads one cell further and the walls clip the boxes
    /// at the z cut faces); with `HALO_GHOST` = 6 and boxes of ≥ 7 cells, bit for bit.
    #[test]
    fn halo_blocks_z_and_another_cut_with_the_q_limiter() {
        blocks_against_one_rank(&[([1, 2, 2], true), ([2, 1, 2], true)], false);
    }

    /// `exact`: every own field bit for bit, else within `TOL`.
    fn blocks_against_one_rank(cases: &[([usize; 3], bool)], exact: bool) {
        const TOL: f64 = 1e-12;
        let mut g = Grid::new([0.0; 3], [1.0 / 16.0; 3], [14, 14, 16]);
        g.boundary = [Boundary::Free, Boundary::Free, Boundary::Wall];
        let mats = vec![gas(1.4)];
        for &(dims, q_limiter) in cases {
            let ranks: usize = dims.iter().product();
            let make = |g: &Grid| HydroStage::new(g, &mats, HydroParams { q_limiter, ..HydroParams::default() }).unwrap();
            let mut one = make(&g);
            let mut p1 = fill_block(&g, &g, &one);
            let mut halos: Vec<BlockHalo> = (0..ranks).map(|r| BlockHalo::new(&g, dims, r).unwrap()).collect();
            let mut st: Vec<(Grid, HydroStage, Particles, Vec<u32>)> = halos
                .iter()
                .map(|h| {
                    let lg = h.block.grid(&g);
                    let mut s = make(&lg);
                    s.set_whole_rows(g.n[1]);
                    let p = fill_block(&g, &lg, &s);
                    (lg, s, p, Vec::new())
                })
                .collect();
            let mut worst = 0.0f64;
            for step in 0..12 {
                let (dt1, _) = one.cfl_limit(&g, &p1);
                let dt = st.iter().map(|(lg, s, lp, _)| s.cfl_limit(lg, lp).0).fold(f64::INFINITY, f64::min);
                if exact || dims[0] * dims[1] == 1 {
                    assert_eq!(dt, dt1, "{dims:?}, step {step}: dt");
                } else {
                    assert!((dt - dt1).abs() <= TOL * dt1, "{dims:?}, step {step}: dt {dt} vs {dt1}");
                }
                one.step(&g, &mut p1, dt1).unwrap();
                for (lg, s, lp, cs) in st.iter_mut() {
                    s.step(lg, lp, dt1).unwrap();
                    *cs = s.cell_start().to_vec();
                }
                // the one-rank particles cell by cell against the owner's
                let cs1 = one.cell_start().to_vec();
                let (f1, fmax): (Vec<&Vec<f64>>, Vec<f64>) = {
                    let f = f64_fields(&p1);
                    let m = f.iter().map(|v| v.iter().fold(0.0f64, |a, x| a.max(x.abs()))).collect();
                    (f, m)
                };
                let mut n_own = 0;
                for (h, (lg, _, lp, cs)) in halos.iter().zip(&st) {
                    let fl = f64_fields(lp);
                    let own = h.block.own_local();
                    for k in own[2].clone() {
                        for j in own[1].clone() {
                            for i in own[0].clone() {
                                let c = lg.idx(i, j, k);
                                let w = g.idx(i + h.block.glo[0], j + h.block.glo[1], k + h.block.glo[2]);
                                let (a, b) = (cs[c] as usize..cs[c + 1] as usize, cs1[w] as usize..cs1[w + 1] as usize);
                                assert_eq!(a.len(), b.len(), "{dims:?}, step {step}: particles in cell {w}");
                                n_own += a.len();
                                for (x, y) in a.zip(b) {
                                    assert_eq!(lp.body[x], p1.body[y]);
                                    for (q, (u, v)) in fl.iter().zip(&f1).enumerate() {
                                        let d = (u[x] - v[y]).abs() / fmax[q].max(f64::MIN_POSITIVE);
                                        if exact || dims[0] * dims[1] == 1 {
                                            assert!(u[x].to_bits() == v[y].to_bits(), "{dims:?}, step {step}: field {q} of particle {y}: {} vs {}", u[x], v[y]);
                                        }
                                        assert!(d <= TOL, "{dims:?}, step {step}: field {q} of particle {y}: {} vs {} ({d:.1e})", u[x], v[y]);
                                        worst = worst.max(d);
                                    }
                                }
                            }
                        }
                    }
                }
                assert_eq!(n_own, p1.len(), "{dims:?}, step {step}: particle count");
                // the exchange, phase by phase over all ranks
                for a in 0..3 {
                    let packs: Vec<[Vec<u8>; 2]> = halos.iter().zip(&st).map(|(h, (lg, _, lp, cs))| h.pack_phase(a, lg, lp, cs)).collect();
                    for (r, (h, (lg, _, lp, cs))) in halos.iter_mut().zip(st.iter_mut()).enumerate() {
                        let [lo, up] = h.blocks.neighbours(r, a);
                        let empty = Vec::new();
                        let from_lower = lo.map_or(&empty, |q| &packs[q][1]);
                        let from_upper = up.map_or(&empty, |q| &packs[q][0]);
                        if lo.is_some() || up.is_some() {
                            h.unpack_phase(a, lg, lp, cs, [&from_lower[..], &from_upper[..]]).unwrap();
                        }
                    }
                }
                for (_, s, _, cs) in st.iter_mut() {
                    s.set_cache(cs.clone());
                }
            }
            assert!(one.lost.lost_mass > 0.0, "matter leaves through the free faces");
            eprintln!("halo_blocks_match_one_rank: {dims:?} (q limiter {q_limiter}): largest difference {worst:.2e} of a field's largest magnitude");
        }
    }
}
