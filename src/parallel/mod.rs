//! Domain decomposition (paper §3, METHOD.md §5): the communicator abstraction the
//! physics is written against, the 3D Cartesian block decomposition of the grid with
//! ghost layers of the stencil depth, and the distributed partitioned tridiagonal sweep.
//!
//! What runs distributed today (`mpirun -n P fpic run`, feature `mpi`): the beam
//! deposition (rays banded over the ranks, per-cell deposits summed exactly as integer
//! energy quanta; on a distributed state per box, `deposit`) and the dynamic phases of the pulses on a distributed state
//! (`dist`: each rank holds its box of a px × py × pz block decomposition and ghost
//! layers, `block::BlockHalo`, runs deposition, hydro with split/merge and strength,
//! damage and EOS on them; dt,
//! histories, peaks and criteria are reduced over the ranks; the state is gathered at the
//! end of each phase). Between pulses the state is replicated; the conduction runs on the
//! hydro's blocks (`block_conduction`) when they cut x or y, else on the z slabs
//! (`conduction`), the relaxation's hydro replicated. Rank 0 alone writes
//! the outputs. See docs/mpi.md for what is exact and what differs at round-off.

use crate::grid::Grid;
use std::cell::RefCell;
use std::rc::Rc;

#[cfg(feature = "mpi")]
pub mod mpi;
pub mod block;
pub mod block_conduction;
pub mod conduction;
pub mod deposit;
pub mod dist;
pub mod slab;
pub mod sweep;

/// Ghost layers of the FPIC stencil (the paper uses 4).
pub const GHOST: usize = 4;

/// What the physics needs from a communicator. Every reduction is deterministic: values
/// are combined in rank order on every rank, so the result does not depend on the order
/// in which messages arrive, and every rank gets the same bits.
pub trait Comm {
    fn rank(&self) -> usize;
    fn size(&self) -> usize;
    /// Wait for every rank.
    fn barrier(&self);
    /// Every rank's bytes, in rank order, on every rank.
    fn all_gather_bytes(&self, data: &[u8]) -> Vec<Vec<u8>>;
    /// Replace `data` on every rank by `root`'s `data`.
    fn broadcast_bytes(&self, root: usize, data: &mut Vec<u8>);
    /// Element-wise sum over ranks in place (integers: exact, order-free).
    fn sum_u64(&self, v: &mut [u64]);
    /// Send `data` to `dest` and return what `src` sent to this rank (one step of a shift
    /// along a line or ring of ranks; None: no partner on that side).
    fn exchange_bytes(&self, dest: Option<usize>, data: &[u8], src: Option<usize>) -> Vec<u8>;

    /// Send `to_lower` to `lower` and `to_upper` to `upper`, and receive into `from_lower`
    /// and `from_upper` what those ranks sent this rank (a halo exchange with both
    /// neighbours of a line or ring; None: no neighbour on that side, its buffer comes back
    /// empty). The buffers are reused. The default makes two shifts one after the other;
    /// MPI sends both ways at once.
    fn neighbour_exchange(&self, lower: Option<usize>, to_lower: &[u8], upper: Option<usize>, to_upper: &[u8], from_lower: &mut Vec<u8>, from_upper: &mut Vec<u8>) {
        *from_lower = self.exchange_bytes(upper, to_upper, lower);
        *from_upper = self.exchange_bytes(lower, to_lower, upper);
    }
    /// Element-wise minimum over the ranks in place, in one all-reduce. The minimum is
    /// exact and order-free, so every rank gets the same bits; for values without NaN
    /// (an MPI minimum with NaN depends on the order).
    fn min_f64s(&self, v: &mut [f64]) {
        if self.size() == 1 {
            return;
        }
        for x in self.all_gather_f64(v).iter().skip(1) {
            for (a, &b) in v.iter_mut().zip(x) {
                *a = a.min(b);
            }
        }
    }

    /// Every rank's values, in rank order.
    fn all_gather_f64(&self, x: &[f64]) -> Vec<Vec<f64>> {
        let bytes: Vec<u8> = x.iter().flat_map(|v| v.to_le_bytes()).collect();
        self.all_gather_bytes(&bytes).iter().map(|b| b.chunks_exact(8).map(|c| f64::from_le_bytes(c.try_into().unwrap_or([0; 8]))).collect()).collect()
    }
    /// Global minimum (dt); NaN on a rank is ignored as `f64::min` does.
    fn min(&self, x: f64) -> f64 {
        self.fold(x, f64::min)
    }
    /// Global maximum (peaks).
    fn max(&self, x: f64) -> f64 {
        self.fold(x, f64::max)
    }
    /// Global sum, added in rank order (deterministic).
    fn sum(&self, x: f64) -> f64 {
        self.fold(x, |a, b| a + b)
    }
    /// `x` of rank 0 combined with those of ranks 1, 2, … in order by `f`.
    fn fold(&self, x: f64, f: fn(f64, f64) -> f64) -> f64 {
        if self.size() == 1 {
            return x;
        }
        let all = self.all_gather_f64(&[x]);
        let mut it = all.iter().map(|v| v.first().copied().unwrap_or(f64::NAN));
        let first = it.next().unwrap_or(x);
        it.fold(first, f)
    }
    /// Rank 0 writes the outputs.
    fn is_root(&self) -> bool {
        self.rank() == 0
    }
}

/// The one-rank communicator.
pub struct Serial;

impl Comm for Serial {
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
    fn exchange_bytes(&self, dest: Option<usize>, data: &[u8], src: Option<usize>) -> Vec<u8> {
        if dest.is_some() && src.is_some() {
            data.to_vec()
        } else {
            Vec::new()
        }
    }
}

/// Return the heap pages freed so far to the system (glibc `malloc_trim`; elsewhere
/// nothing). After a rank of a distributed run drops the whole initial state, glibc keeps
/// most of the freed heap mapped (arrays of a few MB land in the heap once the dynamic mmap
/// threshold has grown past them); trimming lets the rank's resident memory fall to what
/// it holds.
pub fn return_freed_heap() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        extern "C" {
            fn malloc_trim(pad: usize) -> i32;
        }
        // SAFETY: malloc_trim only releases free pages of glibc's own heap
        unsafe {
            malloc_trim(0);
        }
    }
}

thread_local! {
    static WORLD: RefCell<Rc<dyn Comm>> = RefCell::new(Rc::new(Serial));
}

/// The communicator of the calling thread: the MPI world on the thread that called
/// [`set_world`] (the main thread of `fpic run` under mpirun), [`Serial`] everywhere
/// else — so work started on other threads (e.g. a sweep's parallel runs) never joins a
/// collective the other ranks do not make.
pub fn world() -> Rc<dyn Comm> {
    WORLD.with(|w| w.borrow().clone())
}

/// Make `c` the communicator of the calling thread (returns the previous one).
pub fn set_world(c: Rc<dyn Comm>) -> Rc<dyn Comm> {
    WORLD.with(|w| std::mem::replace(&mut *w.borrow_mut(), c))
}

/// Start MPI when this process was launched by mpirun (feature `mpi`) and make it the
/// calling thread's [`world`]. The returned guard finalises MPI when dropped; None in a
/// serial run.
pub fn start() -> Option<Box<dyn std::any::Any>> {
    #[cfg(feature = "mpi")]
    if let Some((c, g)) = mpi::init() {
        set_world(Rc::new(c));
        return Some(Box::new(g));
    }
    None
}

/// `flags` or-ed over the ranks (every rank gets the same answer): for decisions a rank
/// may reach alone, such as a signal or a wall-clock deadline.
pub fn any<const N: usize>(comm: &dyn Comm, flags: [bool; N]) -> [bool; N] {
    if comm.size() == 1 {
        return flags;
    }
    let mut v = flags.map(u64::from);
    comm.sum_u64(&mut v);
    v.map(|x| x > 0)
}

/// Half-open range of the items `0..n` that rank `r` of `p` owns (contiguous blocks in
/// rank order, sizes differing by at most one).
pub fn share(n: usize, p: usize, r: usize) -> std::ops::Range<usize> {
    let (lo, hi) = block_range(n, p.max(1), r.min(p.max(1) - 1));
    lo..hi
}

/// Ranks along x, y, z for `ranks` processes: the valid factorisation with the fewest
/// ghost cells (`block::fewest_ghosts`), 1 × 1 × ranks when none is valid.
pub fn factor(grid: &Grid, ranks: usize) -> [usize; 3] {
    block::fewest_ghosts(grid, ranks, false).unwrap_or([1, 1, ranks.max(1)])
}

/// Cell range [lo, hi) of block `b` of `p` along an axis of `n` cells.
pub fn block_range(n: usize, p: usize, b: usize) -> (usize, usize) {
    let base = n / p;
    let rem = n % p;
    let lo = b * base + b.min(rem);
    (lo, lo + base + usize::from(b < rem))
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn blocks_cover_the_axis_and_factor_minimises_surface() {
        for (n, p) in [(10, 3), (128, 4), (7, 7)] {
            let mut next = 0;
            for b in 0..p {
                let (lo, hi) = block_range(n, p, b);
                assert_eq!(lo, next);
                next = hi;
            }
            assert_eq!(next, n);
        }
        let g = Grid::new([0.0; 3], [1.0; 3], [64, 64, 64]);
        assert_eq!(factor(&g, 8), [2, 2, 2]);
        let g = Grid::new([0.0; 3], [1.0; 3], [256, 16, 16]);
        assert_eq!(factor(&g, 4), [4, 1, 1]);
    }
}
