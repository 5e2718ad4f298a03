//! Entry points of the slab-distributed conduction (`parallel::conduction`, METHOD.md §5)
//! into the serial solver. A rank's [`Conduction`] is built on its z slab with one ghost
//! plane per side and runs the serial plane pass on it — the coefficients at the
//! iterate, the harmonic face conductances, the surface terms, the right-hand side and
//! the x and y sweeps, whose lines lie whole in a plane; the driver does the z sweep
//! across the ranks (partitioned), the Picard control and the acceptance, on the arrays
//! this module lends it. Accessors only: the arithmetic is the serial solver's, so the
//! x and y sweeps give its bits.

use super::{extrapolate, surface_g, Conduction, Source, ThermalProps};
use crate::material::Material;
use std::ops::Range;

/// Where a pass takes its iterate, as in the serial step: the start field Tⁿ, the
/// extrapolation Tⁿ + f (Tⁿ − Tⁿ⁻¹) from the solver's `t_old`, or its `guess` array.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) enum SlabIterate {
    Start,
    Extrapolate(f64),
    Array,
}

/// The materials of a range of planes this step (the serial step's plane classification).
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct SlabPlanes {
    pub bad_index: bool,
    pub nonlinear: bool,
    pub vacuum: bool,
    /// The materials equal those of the last restart (the carried history may be used).
    pub same_mat: bool,
}

/// The work arrays of the slab's solver (all its planes, z slowest) for the driver's z
/// sweep and acceptance, as the serial z sweep sees them after the plane pass.
pub(crate) struct SlabArrays<'a> {
    /// Conductance per volume of the face to the next plane (W/m³/K).
    pub gz: &'a [f64],
    /// Chord heat capacity per volume (J/m³/K).
    pub cap: &'a [f64],
    /// k at the iterate and the surface resistance (written with body surfaces only).
    pub k: &'a [f64],
    pub rs: &'a [f64],
    /// Domain-face conductances of the slab's first plane (−z) and last plane (+z).
    pub face_lo: &'a [f64],
    pub face_hi: &'a [f64],
    /// Δ₂ after the plane pass; the driver stores the new iterate Tⁿ + Δ₃ here.
    pub w: &'a mut [f64],
    /// Tⁿ⁻¹ before the first pass's z sweep, Tⁿ after it.
    pub t_old: &'a mut [f64],
    /// The Picard iterate of the passes after the first.
    pub guess: &'a mut [f64],
    /// ∫Cp dT at Tⁿ.
    pub h_old: &'a mut [f64],
    pub props: &'a [ThermalProps],
}

impl Conduction {
    /// Prepare the property tables and classify the materials of every plane (as a serial
    /// step's start); the aggregates over `planes`.
    pub(crate) fn slab_classify(&mut self, mat: &[u16], materials: &[Material], planes: Range<usize>) -> Result<SlabPlanes, String> {
        self.prepare_props(materials)?;
        self.classify_planes(mat);
        let mut s = SlabPlanes { same_mat: true, ..SlabPlanes::default() };
        for i in &self.plane_info[planes] {
            s.bad_index |= i.bad_index;
            s.nonlinear |= i.nonlinear;
            s.vacuum |= i.vacuum;
            s.same_mat &= i.same_mat;
        }
        Ok(s)
    }

    /// Start without history (∫Cp dT at `t`, the materials remembered).
    pub(crate) fn slab_restart(&mut self, t: &[f64], mat: &[u16]) {
        self.restart(t, mat);
    }

    /// The next Picard iterate: guess += ω (w − guess).
    pub(crate) fn slab_relax(&mut self, omega: f64) {
        self.relax(omega);
    }

    /// The serial plane pass on every plane of the slab; per plane, [`Conduction::slab_plane_out`].
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn slab_plane_pass(&mut self, t: &[f64], rho: &[f64], mat: &[u16], dt: f64, surface: bool, has_vacuum: bool, it: SlabIterate, check: bool) {
        let src = match it {
            SlabIterate::Start => Source::Start,
            SlabIterate::Extrapolate(f) => Source::Extrapolate(f),
            SlabIterate::Array => Source::Array,
        };
        self.plane_phase(t, rho, mat, None, dt, surface, has_vacuum, src, check, false);
    }

    /// Plane `p`'s results of the last plane pass: (Σ G (T − T_amb) over its boundary faces,
    /// Σ S, Σ B Δ₁, Σ B Δ₂ per volume), and with the input check (a cell is bad, Tⁿ equals
    /// the field the last step returned).
    pub(crate) fn slab_plane_out(&self, p: usize) -> ([f64; 4], bool, bool) {
        let o = &self.plane_sums[p];
        (o.sums, o.bad, o.same)
    }

    pub(crate) fn slab_arrays(&mut self) -> SlabArrays<'_> {
        let [fl, fh] = [4, 5].map(|f| self.face_g[f].as_slice());
        SlabArrays {
            gz: &self.gz,
            cap: &self.cap,
            k: &self.k,
            rs: &self.rs,
            face_lo: fl,
            face_hi: fh,
            w: &mut self.w,
            t_old: &mut self.t_old,
            guess: &mut self.guess,
            h_old: &mut self.h_old,
            props: &self.props,
        }
    }

    /// (The last step succeeded and its arrays carry over, its dt.)
    pub(crate) fn slab_history(&self) -> (bool, f64) {
        (self.history, self.prev_dt)
    }

    pub(crate) fn slab_set_history(&mut self, history: bool, dt: f64) {
        self.history = history;
        if history {
            self.prev_dt = dt;
        }
    }
}

/// The serial surface conductance per volume (half cell in series with resistance `r`).
#[inline(always)]
pub(crate) fn slab_surface_g(k: f64, r: f64, dx: f64) -> f64 {
    surface_g(k, r, dx)
}

/// The serial extrapolated first iterate.
#[inline(always)]
pub(crate) fn slab_extrapolate(t: f64, t_prev: f64, f: f64) -> f64 {
    extrapolate(t, t_prev, f)
}
