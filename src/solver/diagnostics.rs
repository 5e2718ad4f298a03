//! Per-particle derived quantities (von Mises, principal stress, criteria ratios) and
//! the trackers that keep the worst value of every criterion over space, time and
//! pulses, the per-pulse peaks and the time histories.

use crate::material::{Material, Phase};
use crate::particles::Particles;
use crate::scene::Scene;
use crate::verdict::{CriterionKind, Observation};

/// Von Mises stress of a deviator in Voigt order (Pa): sqrt(3/2 s:s).
#[inline]
pub fn von_mises(s: [f64; 6]) -> f64 {
    let ss = s[0] * s[0] + s[1] * s[1] + s[2] * s[2] + 2.0 * (s[3] * s[3] + s[4] * s[4] + s[5] * s[5]);
    (1.5 * ss).sqrt()
}

/// Deviator of particle `i` (zeros without strength).
#[inline]
pub fn deviator(p: &Particles, i: usize) -> [f64; 6] {
    match &p.strength {
        Some(st) => [st.s[0][i], st.s[1][i], st.s[2][i], st.s[3][i], st.s[4][i], st.s[5][i]],
        None => [0.0; 6],
    }
}

/// Principal stresses (descending, tension positive) of σ = s − pI.
pub fn principal(s: [f64; 6], p: f64) -> [f64; 3] {
    crate::material::strength::tensor::principal_stresses(&s, p)
}

/// Derived per-particle quantities at one instant.
#[derive(Clone, Debug, Default)]
pub struct Derived {
    pub von_mises: Vec<f64>,
    pub max_principal: Vec<f64>,
    pub min_principal: Vec<f64>,
}

pub fn derive(p: &Particles) -> Derived {
    use rayon::prelude::*;
    let n = p.len();
    if p.strength.is_none() {
        // σ = −pI: all principal stresses −p
        let mp: Vec<f64> = p.p.par_iter().map(|x| -x).collect();
        return Derived { von_mises: vec![0.0; n], max_principal: mp.clone(), min_principal: mp };
    }
    let r: Vec<(f64, f64, f64)> = (0..n)
        .into_par_iter()
        .map(|i| {
            let s = deviator(p, i);
            let pr = principal(s, p.p[i]);
            (von_mises(s), pr[0], pr[2])
        })
        .collect();
    Derived {
        von_mises: r.iter().map(|x| x.0).collect(),
        max_principal: r.iter().map(|x| x.1).collect(),
        min_principal: r.iter().map(|x| x.2).collect(),
    }
}

/// Index of a criterion kind in [`CriterionKind::ALL`] (the tracker's slot).
fn slot(k: CriterionKind) -> usize {
    CriterionKind::ALL.iter().position(|&x| x == k).unwrap_or(0)
}

/// Worst value of one criterion for one body.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
struct Worst {
    kind: CriterionKind,
    body: usize,
    /// ratio value/limit at the worst point
    ratio: f64,
    value: f64,
    limit: f64,
    at: [f64; 3],
    time: f64,
    pulse: usize,
}

/// Keeps the worst of every criterion over the run.
#[derive(Clone, serde::Serialize, serde::Deserialize)]
pub struct CriteriaTracker {
    worst: Vec<Worst>,
    bodies: Vec<String>,
    materials: Vec<String>,
    /// Materials per body.
    body_material: Vec<usize>,
    /// Stress criteria apply only when the dynamics ran (hydro on): a deposition-only run
    /// has no stresses.
    stress: bool,
    /// Strength model per material (for Y(T, p, εp)); rebuilt by `attach`.
    #[serde(skip)]
    models: Vec<Option<crate::material::strength::StrengthModel>>,
    /// Fatigue (only with `criteria.endurance_limit`): per body, per grid cell, the largest
    /// principal stress and the most compressive one seen in that cell over the train (Pa),
    /// see [`fatigue_amplitude`]. Empty until a particle of the body is seen.
    #[serde(default)]
    fatigue: Vec<FatigueCells>,
    /// The grid whose cells index `fatigue` when it is not the scene's: a rank's box grid
    /// on a distributed state (`parallel::dist`), so that no rank holds whole-grid arrays.
    #[serde(skip)]
    fatigue_grid: Option<crate::grid::Grid>,
    /// Ratcheting per body: (pulse, largest accumulated plastic strain at its last
    /// observation) for every pulse observed with its dynamics simulated, in pulse order.
    #[serde(default)]
    ratchet: Vec<Vec<(usize, f64)>>,
    /// Pulses in the train (the beam's `pulses.count`; 1 without a beam).
    #[serde(default)]
    pulse_count: usize,
    /// Time between pulses (s).
    #[serde(default)]
    period: f64,
}

/// Stress extremes per grid cell of one body, for the fatigue criterion. Tracked on the
/// fixed grid, not per particle: particles are split, merged and reordered, while a
/// solid target moves by micrometres, so a cell follows the same material.
#[derive(Clone, Debug, Default, serde::Serialize, serde::Deserialize)]
pub struct FatigueCells {
    /// max over time of σ1 in the cell (Pa); starts at 0, the unloaded state before the
    /// first pulse being a point of every cycle.
    hi: Vec<f64>,
    /// min over time of σ3 in the cell (Pa); starts at 0.
    lo: Vec<f64>,
}

/// Alternating stress amplitude (Pa) of a cell whose principal stresses stayed within
/// [`lo`, `hi`] over the train: σ_a = (max σ1 − min σ3)/2. For every direction n the normal
/// stress σ_nn(t) lies in [σ3(t), σ1(t)], so this bounds the half-range of every normal
/// stress component from above (a conservative multiaxial amplitude, in the spirit of the
/// Tresca criterion); mean stress is not corrected for (no Goodman line), which is also
/// conservative for the compressive mean stress of a heated target.
pub fn fatigue_amplitude(hi: f64, lo: f64) -> f64 {
    0.5 * (hi - lo)
}

/// Per-pulse peaks.
#[derive(Clone, Debug, Default, serde::Serialize, serde::Deserialize)]
#[allow(non_snake_case)]
pub struct PulsePeaks {
    pub pulse: usize,
    pub peak_temperature_K: f64,
    pub max_von_mises_Pa: f64,
    pub max_principal_stress_Pa: f64,
    pub plastic_strain: f64,
    pub max_porosity: f64,
    pub phase_time_s: f64,
    /// Mean temperature of the target at the end of the pulse's cooling (K).
    pub end_mean_temperature_K: f64,
    /// Largest residual von Mises stress at the end of the pulse (Pa).
    pub residual_von_mises_Pa: f64,
    /// True if this pulse was not simulated but taken from the cyclic steady state.
    pub extrapolated: bool,
    /// True if this pulse's dynamic phase (stress waves) was simulated.
    pub dynamic: bool,
    /// The quasi-static relaxation after the pulse's cooling, if one ran.
    #[serde(default)]
    pub relaxation: Option<super::relax::Relaxation>,
    /// Implicit steps of the cooling to the next pulse (0: none ran), and how many of
    /// them were halved by the step control (`stages::ThermalStage::step_on`).
    #[serde(default)]
    pub cooling_steps: usize,
    #[serde(default)]
    pub cooling_halvings: usize,
    /// A bound on the cooling's time error (K, the largest over the particles):
    /// Richardson against the plan with every step halved, for order ≥ 1
    /// (`stages::ThermalStage::time_error`); evaluated for the run's first cooling.
    #[serde(default)]
    pub cooling_time_error_bound_K: Option<f64>,
}

/// Global peaks for verdict.json.
#[derive(Clone, Debug, Default, serde::Serialize, serde::Deserialize)]
pub struct Peaks {
    pub temperature: f64,
    pub specific_energy: f64,
    pub pressure: f64,
    pub von_mises: f64,
    pub max_principal: f64,
    pub plastic_strain: f64,
    pub porosity: f64,
    pub temperature_time: f64,
    pub von_mises_time: f64,
}

impl CriteriaTracker {
    pub fn new(s: &Scene, stress: bool) -> Self {
        CriteriaTracker {
            stress,
            worst: vec![],
            bodies: s.target.bodies.iter().map(|b| b.name.clone()).collect(),
            materials: s.target.materials.iter().map(|m| m.name.clone()).collect(),
            body_material: s.target.bodies.iter().map(|b| b.material_index).collect(),
            models: s.target.materials.iter().map(crate::material::strength::StrengthModel::from_material).collect(),
            fatigue: vec![],
            fatigue_grid: None,
            ratchet: vec![vec![]; s.target.bodies.len()],
            pulse_count: s.beam.as_ref().map_or(1, |b| b.pulses.count),
            period: s.beam.as_ref().map_or(0.0, |b| b.pulses.period),
        }
    }

    /// Stress criteria on or off (off in pulses whose dynamics is not simulated).
    pub fn set_stress(&mut self, on: bool) {
        self.stress = on;
    }

    /// Index the fatigue cells on `g` from now on (a rank's box grid), each body's
    /// whole-grid extremes cut to it by `cut` (`Distributed::to_box`).
    pub fn fatigue_on(&mut self, g: &crate::grid::Grid, cut: impl Fn(&[f64]) -> Vec<f64>) {
        for f in self.fatigue.iter_mut().filter(|f| !f.hi.is_empty()) {
            f.hi = cut(&f.hi);
            f.lo = cut(&f.lo);
        }
        self.fatigue_grid = Some(g.clone());
    }

    /// Bodies with fatigue cells (0 without `criteria.endurance_limit`).
    pub fn fatigue_bodies(&self) -> usize {
        self.fatigue.len()
    }

    /// Body `b`'s fatigue extremes (max σ1, min σ3 per cell of the grid they are indexed
    /// on; None before a particle of the body was seen, i.e. all zeros).
    pub fn fatigue_cells(&self, b: usize) -> Option<(&[f64], &[f64])> {
        self.fatigue.get(b).filter(|f| !f.hi.is_empty()).map(|f| (&f.hi[..], &f.lo[..]))
    }

    /// Take the fatigue cells out (for a merge that leaves each rank its own), and put them
    /// back with [`CriteriaTracker::put_fatigue`].
    pub fn take_fatigue(&mut self) -> (Vec<FatigueCells>, Option<crate::grid::Grid>) {
        (std::mem::take(&mut self.fatigue), self.fatigue_grid.take())
    }

    /// The fatigue cells taken by [`CriteriaTracker::take_fatigue`].
    pub fn put_fatigue(&mut self, f: (Vec<FatigueCells>, Option<crate::grid::Grid>)) {
        (self.fatigue, self.fatigue_grid) = f;
    }

    /// Body-by-body whole-grid fatigue extremes (a checkpoint's, gathered onto rank 0):
    /// indexed on the scene's grid again.
    pub fn set_whole_fatigue(&mut self, f: Vec<(Vec<f64>, Vec<f64>)>) {
        self.fatigue = f.into_iter().map(|(hi, lo)| FatigueCells { hi, lo }).collect();
        self.fatigue_grid = None;
    }

    /// Rebuild the derived models (after a checkpoint was read).
    pub fn attach(&mut self, s: &Scene) {
        self.models = s.target.materials.iter().map(crate::material::strength::StrengthModel::from_material).collect();
    }

    fn offer(&mut self, kind: CriterionKind, body: usize, value: f64, limit: f64, at: [f64; 3], time: f64, pulse: usize) {
        if !(limit > 0.0) || !value.is_finite() {
            return;
        }
        let ratio = value / limit;
        match self.worst.iter_mut().find(|w| w.kind == kind && w.body == body) {
            Some(w) => {
                if ratio > w.ratio {
                    *w = Worst { kind, body, ratio, value, limit, at, time, pulse };
                }
            }
            None => self.worst.push(Worst { kind, body, ratio, value, limit, at, time, pulse }),
        }
    }

    /// Look at every particle now.
    #[allow(clippy::too_many_arguments)]
    pub fn observe(&mut self, s: &Scene, mats: &[Material], p: &Particles, d: &Derived, melt: &[f64], time: f64, pulse: usize) {
        let c = &s.target.criteria;
        // per body and criterion: find the particle with the worst ratio first (cheap scan)
        let nb = self.bodies.len();
        let nk = CriterionKind::ALL.len();
        let mut best = vec![(f64::NEG_INFINITY, usize::MAX, 0.0f64, 0.0f64); nb * nk];
        let mut put = |b: usize, k: usize, i: usize, value: f64, limit: f64| {
            if limit > 0.0 && value.is_finite() {
                let r = value / limit;
                let e = &mut best[b * nk + k];
                if r > e.0 {
                    *e = (r, i, value, limit);
                }
            }
        };
        let grid = self.fatigue_grid.clone().unwrap_or_else(|| s.target.domain.grid());
        let fatigue = c.endurance_limit.filter(|_| self.stress);
        if fatigue.is_some() && self.fatigue.len() < nb {
            self.fatigue.resize_with(nb, FatigueCells::default);
        }
        for i in 0..p.len() {
            let b = p.body[i] as usize;
            let m = &mats[p.material[i] as usize];
            let t = p.temperature[i];
            // fatigue: widen the cell's stress range, offer its amplitude
            if let (Some(limit), Phase::Solid) = (fatigue, m.phase) {
                if let Some([ci, cj, ck]) = grid.cell_of([p.x[0][i], p.x[1][i], p.x[2][i]]) {
                    let f = &mut self.fatigue[b];
                    if f.hi.is_empty() {
                        f.hi = vec![0.0; grid.cells()];
                        f.lo = vec![0.0; grid.cells()];
                    }
                    let cell = grid.idx(ci, cj, ck);
                    f.hi[cell] = f.hi[cell].max(d.max_principal[i]);
                    f.lo[cell] = f.lo[cell].min(d.min_principal[i]);
                    put(b, slot(CriterionKind::Fatigue), i, fatigue_amplitude(f.hi[cell], f.lo[cell]), limit);
                }
            }
            // yield
            if let (Some(st), true) = (&p.strength, self.stress) {
                if m.phase == Phase::Solid && !m.brittle && m.yield_strength.is_some() {
                    if let Some(model) = &self.models[p.material[i] as usize] {
                        let y = model.yield_strength(st.eps_p[i], p.rho[i], p.p[i], t, 0.0);
                        put(b, slot(CriterionKind::Yield), i, d.von_mises[i], y / c.yield_safety_factor);
                    }
                }
            }
            // brittle
            if m.brittle && self.stress {
                if let (Some(ts), Some(cs)) = (&m.tensile_strength, &m.compressive_strength) {
                    let (st, sc) = (ts.at(t), cs.at(t));
                    let s6 = deviator(p, i);
                    let j2 = 0.5 * (s6[0] * s6[0] + s6[1] * s6[1] + s6[2] * s6[2]) + s6[3] * s6[3] + s6[4] * s6[4] + s6[5] * s6[5];
                    let eq = crate::material::brittle::stassi_dalia(-3.0 * p.p[i], j2, sc / st);
                    put(b, slot(CriterionKind::BrittleTension), i, eq, st / c.fracture_safety_factor);
                    put(b, slot(CriterionKind::BrittleCompression), i, -d.min_principal[i], sc / c.fracture_safety_factor);
                } else if let Some(ts) = &m.tensile_strength {
                    put(b, slot(CriterionKind::BrittleTension), i, d.max_principal[i], ts.at(t) / c.fracture_safety_factor);
                }
            }
            // temperature limits
            if m.phase == Phase::Solid && c.melting_must_stay_solid {
                if let Some(tl) = m.solid_limit_temperature() {
                    // while melting, T sits at T_m: count the molten fraction beyond it
                    let v = if melt[i] > 0.0 { tl * (1.0 + melt[i]) } else { t };
                    put(b, slot(CriterionKind::Melting), i, v, tl);
                }
            }
            if m.phase == Phase::Liquid {
                if let Some(tb) = m.boiling_temperature {
                    put(b, slot(CriterionKind::Boiling), i, t, tb);
                }
            }
            if let Some(cap) = c.max_temperature {
                put(b, slot(CriterionKind::TemperatureCap), i, t, cap);
            }
            if let Some(dm) = &p.damage {
                let lim = c.max_porosity.or(m.damage.as_ref().map(|k| k.vp_crit));
                if let Some(lim) = lim {
                    put(b, slot(CriterionKind::Porosity), i, dm.vp[i], lim);
                }
                put(b, slot(CriterionKind::Fractured), i, dm.fractured[i] as f64, 1.0);
            }
            if let Some(st) = &p.strength {
                if m.phase == Phase::Solid && m.yield_strength.is_some() {
                    put(b, slot(CriterionKind::Ratcheting), i, st.eps_p[i], c.max_plastic_strain);
                }
            }
        }
        if self.stress {
            if self.ratchet.len() < nb {
                self.ratchet.resize(nb, vec![]);
            }
            for (b, r) in self.ratchet.iter_mut().enumerate() {
                let e = best[b * nk + slot(CriterionKind::Ratcheting)];
                if e.1 == usize::MAX {
                    continue;
                }
                match r.last_mut() {
                    Some(last) if last.0 == pulse => last.1 = last.1.max(e.2),
                    _ => r.push((pulse, e.2)),
                }
            }
        }
        for b in 0..nb {
            for (k, kind) in CriterionKind::ALL.iter().enumerate() {
                let (r, i, value, limit) = best[b * nk + k];
                if i != usize::MAX && r > f64::NEG_INFINITY {
                    self.offer(*kind, b, value, limit, [p.x[0][i], p.x[1][i], p.x[2][i]], time, pulse);
                }
            }
        }
    }

    /// Fold in the tracker of another rank of a distributed run (`parallel::dist`), which
    /// observed its own particles and copies of its neighbours' (ghosts): per criterion
    /// and body the larger ratio wins, on a tie the earlier time, then `self` (fold the
    /// ranks in rank order: the result is the one-rank tracker's); the fatigue cell
    /// extremes and the per-pulse plastic strain take their extremes over the two.
    pub fn merge(&mut self, other: &CriteriaTracker) {
        for w in &other.worst {
            match self.worst.iter_mut().find(|x| x.kind == w.kind && x.body == w.body) {
                Some(x) => {
                    if w.ratio > x.ratio || (w.ratio == x.ratio && w.time < x.time) {
                        *x = w.clone();
                    }
                }
                None => self.worst.push(w.clone()),
            }
        }
        if self.fatigue.len() < other.fatigue.len() {
            self.fatigue.resize_with(other.fatigue.len(), FatigueCells::default);
        }
        for (a, b) in self.fatigue.iter_mut().zip(&other.fatigue) {
            if a.hi.is_empty() {
                a.clone_from(b);
            } else if !b.hi.is_empty() {
                a.hi.iter_mut().zip(&b.hi).for_each(|(x, &y)| *x = x.max(y));
                a.lo.iter_mut().zip(&b.lo).for_each(|(x, &y)| *x = x.min(y));
            }
        }
        if self.ratchet.len() < other.ratchet.len() {
            self.ratchet.resize(other.ratchet.len(), vec![]);
        }
        for (a, b) in self.ratchet.iter_mut().zip(&other.ratchet) {
            for &(pulse, e) in b {
                match a.iter_mut().find(|x| x.0 == pulse) {
                    Some(x) => x.1 = x.1.max(e),
                    None => a.push((pulse, e)),
                }
            }
            a.sort_by_key(|x| x.0);
        }
    }

    /// Plastic strain that the pulses of the train whose dynamics was not simulated would
    /// add, for body `b`: their number times the increment of the last simulated pulse that
    /// followed a simulated one (the first pulse's strain when only one is simulated). The
    /// first pulses carry the initial plastic flow, later ones the per-cycle ratchet; the
    /// increment of the maximum over particles bounds each particle's increment, so the
    /// sum is an upper bound as long as the ratchet does not grow from pulse to pulse.
    /// 0 when every pulse was simulated (or none).
    pub fn unsimulated_plastic_strain(&self, b: usize) -> f64 {
        let Some(r) = self.ratchet.get(b).filter(|r| !r.is_empty()) else {
            return 0.0;
        };
        let missing = self.pulse_count.saturating_sub(r.len());
        if missing == 0 {
            return 0.0;
        }
        let mut inc = r[0].1;
        for w in r.windows(2) {
            if w[1].0 == w[0].0 + 1 {
                inc = w[1].1 - w[0].1;
            }
        }
        missing as f64 * inc.max(0.0)
    }

    /// Observations for the verdict. Ratcheting is the plastic strain accumulated over the
    /// whole train: the simulated pulses plus [`Self::unsimulated_plastic_strain`]; it is
    /// then placed at the end of the train (the last pulse, at the worst instant's phase).
    pub fn observations(&self) -> Vec<Observation> {
        self.worst
            .iter()
            .map(|w| {
                let extra = if w.kind == CriterionKind::Ratcheting { self.unsimulated_plastic_strain(w.body) } else { 0.0 };
                let (time, pulse) = if extra > 0.0 {
                    let last = self.pulse_count.saturating_sub(1);
                    (w.time + (last as f64 - w.pulse as f64) * self.period, last)
                } else {
                    (w.time, w.pulse)
                };
                (w, w.value + extra, time, pulse)
            })
            .map(|(w, value, time, pulse)| Observation {
                kind: w.kind,
                body: self.bodies[w.body].clone(),
                material: self.materials[self.body_material[w.body]].clone(),
                value,
                limit: w.limit,
                location: w.at,
                time_s: time,
                pulse,
                error_estimate: None,
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::{load, SceneInput};

    /// One graphite particle of the default slab with pressure `p` (no strength: σ = −pI).
    fn one_particle(x: [f64; 3], p: f64) -> Particles {
        Particles {
            body: vec![0],
            material: vec![0],
            x: [vec![x[0]], vec![x[1]], vec![x[2]]],
            h: [vec![1e-4], vec![1e-4], vec![1e-4]],
            mass: vec![1e-6],
            rho: vec![1830.0],
            e: vec![0.0],
            p: vec![p],
            c: vec![2000.0],
            u: [vec![0.0], vec![0.0], vec![0.0]],
            temperature: vec![300.0],
            strength: None,
            damage: None,
        }
    }

    /// Two ranks' trackers, each of which saw its own particles and a ghost copy of the
    /// other's nearest one, folded in rank order, are the tracker that saw every particle:
    /// the same worst value, place and time of every criterion, the fatigue cells and the
    /// per-pulse plastic strain included.
    #[test]
    fn merged_rank_trackers_are_the_one_rank_tracker() {
        let s = load(&SceneInput::Default, &["target.criteria.endurance_limit=\"10 MPa\"".to_string()]).unwrap();
        let mats = s.target.materials.clone();
        let zs = [5e-3, 10e-3, 20e-3, 30e-3];
        let mut one = CriteriaTracker::new(&s, true);
        let (mut r0, mut r1) = (CriteriaTracker::new(&s, true), CriteriaTracker::new(&s, true));
        for (step, p) in [[-5e6, 2e6, -7e6, 1e6], [8e6, -9e6, 3e6, -7e6], [1e6, 1e6, -2e6, 0.0]].iter().enumerate() {
            let time = 1e-6 * (step + 1) as f64;
            let cat = |idx: &[usize]| {
                let mut q = one_particle([0.0, 0.0, zs[idx[0]]], p[idx[0]]);
                for &i in &idx[1..] {
                    let r = one_particle([0.0, 0.0, zs[i]], p[i]);
                    q.body.extend(r.body);
                    q.material.extend(r.material);
                    for a in 0..3 {
                        q.x[a].extend(&r.x[a]);
                        q.h[a].extend(&r.h[a]);
                        q.u[a].extend(&r.u[a]);
                    }
                    q.mass.extend(r.mass);
                    q.rho.extend(r.rho);
                    q.e.extend(r.e);
                    q.p.extend(r.p);
                    q.c.extend(r.c);
                    q.temperature.extend(r.temperature);
                }
                q
            };
            for (tr, idx) in [(&mut one, &[0usize, 1, 2, 3][..]), (&mut r0, &[0, 1, 2][..]), (&mut r1, &[1, 2, 3][..])] {
                let q = cat(idx);
                tr.observe(&s, &mats, &q, &derive(&q), &vec![0.0; idx.len()], time, step);
            }
        }
        let mut merged = r0.clone();
        merged.merge(&r1);
        let key = |o: &Observation| (format!("{:?}", o.kind), o.body.clone());
        let mut a = one.observations();
        let mut b = merged.observations();
        a.sort_by_key(key);
        b.sort_by_key(key);
        assert_eq!(a.len(), b.len());
        assert!(a.iter().any(|o| o.kind == CriterionKind::Fatigue));
        for (x, y) in a.iter().zip(&b) {
            assert_eq!((x.kind, x.value, x.limit, x.location, x.time_s, x.pulse), (y.kind, y.value, y.limit, y.location, y.time_s, y.pulse));
        }
    }

    fn fatigue_of(t: &CriteriaTracker) -> Option<Observation> {
        t.observations().into_iter().find(|o| o.kind == CriterionKind::Fatigue)
    }

    #[test]
    fn fatigue_amplitude_is_half_the_principal_stress_range_per_cell() {
        let s = load(&SceneInput::Default, &["target.criteria.endurance_limit=\"10 MPa\"".to_string()]).unwrap();
        let mats = s.target.materials.clone();
        let at = [0.0, 0.0, 20e-3];
        let mut tr = CriteriaTracker::new(&s, true);
        // tension 5 MPa, then compression 8 MPa in the same cell: σ_a = (5 + 8)/2 MPa
        for (time, p) in [(1e-6, -5e6), (2e-6, 8e6), (3e-6, 1e6)] {
            let q = one_particle(at, p);
            tr.observe(&s, &mats, &q, &derive(&q), &[0.0], time, 0);
        }
        let f = fatigue_of(&tr).expect("fatigue evaluated when endurance_limit is set");
        assert_eq!(f.value, 6.5e6);
        assert_eq!(f.limit, 10e6);
        assert_eq!(f.time_s, 2e-6, "when the amplitude was reached");
        // a larger tension elsewhere (another cell) alone: (9 − 0)/2 < 6.5 MPa
        let q = one_particle([0.0, 0.0, 30e-3], -9e6);
        tr.observe(&s, &mats, &q, &derive(&q), &[0.0], 4e-6, 1);
        assert_eq!(fatigue_of(&tr).unwrap().value, 6.5e6);
        // in the first cell it extends the range: (9 + 8)/2
        let q = one_particle(at, -9e6);
        tr.observe(&s, &mats, &q, &derive(&q), &[0.0], 5e-6, 1);
        let f = fatigue_of(&tr).unwrap();
        assert_eq!((f.value, f.pulse), (8.5e6, 1));
        // pulses without dynamics (stress off) do not count
        tr.set_stress(false);
        let q = one_particle(at, -20e6);
        tr.observe(&s, &mats, &q, &derive(&q), &[0.0], 6e-6, 2);
        assert_eq!(fatigue_of(&tr).unwrap().value, 8.5e6);
        // the state survives a checkpoint (serde) unchanged
        let back: CriteriaTracker = serde_json::from_str(&serde_json::to_string(&tr).unwrap()).unwrap();
        assert_eq!(back.observations(), tr.observations());
        // no endurance limit: no fatigue criterion (a graphite slab has no ratcheting)
        let s0 = load(&SceneInput::Default, &[]).unwrap();
        let mut t0 = CriteriaTracker::new(&s0, true);
        let q = one_particle(at, -5e6);
        t0.observe(&s0, &mats, &q, &derive(&q), &[0.0], 1e-6, 0);
        assert!(fatigue_of(&t0).is_none());
    }

    #[test]
    fn ratcheting_adds_the_unsimulated_pulses_of_the_train() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
        let input = SceneInput::Files {
            target: dir.join("targets/tungsten-dump.toml"),
            beam: Some(dir.join("beams/u238-1gev-fast.toml")),
        };
        let sets = ["beam.pulses.count=10".to_string(), "beam.pulses.period=\"2 s\"".to_string()];
        let s = load(&input, &sets).unwrap();
        let mats = s.target.materials.clone();
        let with_eps = |eps: f64| {
            let mut q = one_particle([0.0, 0.0, 5e-3], 0.0);
            q.rho = vec![19300.0];
            q.strength = Some(crate::particles::StrengthFields { s: std::array::from_fn(|_| vec![0.0]), eps_p: vec![eps] });
            q
        };
        let mut tr = CriteriaTracker::new(&s, true);
        // pulses 0 and 1 and the last simulated, 2..8 deposition + conduction only
        for (pulse, eps, dynamic) in [(0, 1.0e-3, true), (1, 1.2e-3, true), (5, 1.2e-3, false), (9, 1.3e-3, true)] {
            tr.set_stress(dynamic);
            let q = with_eps(eps);
            tr.observe(&s, &mats, &q, &derive(&q), &[0.0], pulse as f64 * 2.0 + 1e-6, pulse);
        }
        // 7 unsimulated pulses × the increment 0.2e-3 of pulse 1
        assert!((tr.unsimulated_plastic_strain(0) - 1.4e-3).abs() < 1e-15);
        let r = tr.observations().into_iter().find(|o| o.kind == CriterionKind::Ratcheting).unwrap();
        assert!((r.value - 2.7e-3).abs() < 1e-15, "{}", r.value);
        assert_eq!((r.limit, r.pulse), (2e-3, 9));
        assert!((r.time_s - (18.0 + 1e-6)).abs() < 1e-12);
        // every pulse simulated: nothing added
        let s1 = load(&input, &["beam.pulses.count=2".to_string()]).unwrap();
        let mut t1 = CriteriaTracker::new(&s1, true);
        for (pulse, eps) in [(0, 1.0e-3), (1, 1.2e-3)] {
            let q = with_eps(eps);
            t1.observe(&s1, &mats, &q, &derive(&q), &[0.0], pulse as f64 + 1e-6, pulse);
        }
        let r = t1.observations().into_iter().find(|o| o.kind == CriterionKind::Ratcheting).unwrap();
        assert_eq!((r.value, r.pulse), (1.2e-3, 1));
    }
}
