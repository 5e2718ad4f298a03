//! Building the stages of the plan: hydro (with the strength hook when strength runs),
//! spall damage, and heat conduction with the particle ↔ grid energy exchange.

use super::stage::{DtLimit, FieldId, Stage, StageError, State};
use super::transfer;
use super::Plan;
use crate::hydro::stage::{DeviatorUpdate, HydroParams, HydroStage};
use crate::material::damage::kanel_1996::{self, Kanel};
use crate::material::eos::EosModel;
use crate::material::strength::StrengthModel;
use crate::material::CaloricCurve;
use crate::scene::{Scene, ThermalBoundary};

/// Strength models per material, as the hydro's deviator hook. A material without a
/// model (liquid, gas) carries no deviator.
pub struct StrengthHook {
    models: Vec<Option<StrengthModel>>,
}

impl StrengthHook {
    /// The hook of `materials` (by material index); an error names a strength spec that
    /// cannot be resolved.
    pub fn new(materials: &[crate::material::Material]) -> Result<StrengthHook, String> {
        Ok(StrengthHook { models: materials.iter().map(StrengthModel::try_from_material).collect::<Result<Vec<_>, _>>()? })
    }
}

impl DeviatorUpdate for StrengthHook {
    fn update(&self, material: u16, s: &mut [f64; 6], eps_p: &mut f64, l: &[[f64; 3]; 3], dt: f64, rho: f64, p: f64, t: f64) -> f64 {
        match &self.models[material as usize] {
            Some(m) => m.update(s, eps_p, l, dt, rho, p, t),
            None => {
                *s = [0.0; 6];
                0.0
            }
        }
    }
    fn shear_modulus(&self, material: u16, rho: f64, p: f64, t: f64) -> f64 {
        self.models[material as usize].as_ref().map(|m| m.shear_modulus(rho, p, t)).unwrap_or(0.0)
    }
}

/// The hydro stage of a scene.
pub fn hydro(s: &Scene, plan: &Plan, _eos: &[EosModel]) -> Result<Box<dyn Stage>, String> {
    let params = HydroParams { cfl: s.numerics.cfl, q_lin: s.numerics.q_linear, q_quad: s.numerics.q_quadratic, ..HydroParams::default() };
    let mut h = HydroStage::new(&s.target.domain.grid(), &s.target.materials, params)?;
    if plan.strength {
        h = h.with_deviator(Box::new(StrengthHook::new(&s.target.materials)?));
    }
    Ok(Box::new(h))
}

/// Kanel et al. (1996) porosity growth per particle after each hydro step; a fractured
/// particle has its stresses relaxed (it gets a free surface).
pub struct DamageStage {
    models: Vec<Option<Kanel>>,
}

impl DamageStage {
    /// The damage stage of `materials` (by material index; a material without a Kanel
    /// spec takes no damage).
    pub fn new(materials: &[crate::material::Material]) -> Result<DamageStage, String> {
        Ok(DamageStage { models: materials.iter().map(Kanel::try_from_material).collect::<Result<Vec<_>, _>>()? })
    }
}

/// The damage stage of a scene.
pub fn damage(s: &Scene) -> Result<Box<dyn Stage>, String> {
    Ok(Box::new(DamageStage::new(&s.target.materials)?))
}

impl Stage for DamageStage {
    fn name(&self) -> &'static str {
        "damage"
    }
    fn reads(&self) -> &'static [FieldId] {
        &[FieldId::Pressure, FieldId::StressDeviator]
    }
    fn writes(&self) -> &'static [FieldId] {
        &[FieldId::Porosity, FieldId::StressDeviator, FieldId::Pressure]
    }
    fn dt_limit(&self, _state: &State) -> Option<DtLimit> {
        None
    }
    fn run(&mut self, st: &mut State, dt: f64) -> Result<(), StageError> {
        let p = &mut st.particles;
        let n = p.len();
        let Some(dm) = p.damage.as_mut() else { return Ok(()) };
        for i in 0..n {
            let Some(k) = &self.models[p.material[i] as usize] else { continue };
            // the flag follows the pore volume, which the remap averages by mass: a
            // particle merged from fractured and intact pieces is fractured only when its
            // mean porosity is critical (the remap's max-merge of the flag would spread
            // fracture by one cell per step)
            dm.fractured[i] = (dm.vp[i] >= k.spec.vp_crit * (1.0 - 1e-9)) as u8;
            let mut s6 = match &p.strength {
                Some(sf) => [sf.s[0][i], sf.s[1][i], sf.s[2][i], sf.s[3][i], sf.s[4][i], sf.s[5][i]],
                None => [0.0; 6],
            };
            if dm.fractured[i] != 0 {
                // a fractured particle carries no tension
                let mut pr = p.p[i];
                if kanel_1996::relax_fractured(&mut s6, &mut pr) {
                    p.p[i] = pr;
                }
            } else {
                let sigma = kanel_1996::mean_tension(&s6, p.p[i]);
                let newly = k.step(&mut dm.vp[i], &mut dm.sigma_max[i], &mut dm.fractured[i], sigma, dt);
                if newly {
                    let mut pr = p.p[i];
                    kanel_1996::relax_fractured(&mut s6, &mut pr);
                    p.p[i] = pr;
                }
            }
            if let Some(sf) = p.strength.as_mut() {
                for c in 0..6 {
                    sf.s[c][i] = s6[c];
                }
            }
        }
        Ok(())
    }
}

/// Heat conduction on the grid (implicit ADI) with the energy exchange to the particles.
pub struct ThermalStage {
    cond: crate::thermal::adi::Conduction,
    curves: Vec<CaloricCurve>,
}

impl ThermalStage {
    pub fn new(s: &Scene) -> Result<ThermalStage, String> {
        use crate::thermal::adi::{BoundaryCondition, ThermalParams};
        let bc = match &s.target.thermal {
            ThermalBoundary::Insulated => BoundaryCondition::Insulated,
            ThermalBoundary::Fixed { temperature } => BoundaryCondition::Fixed { t: *temperature },
            ThermalBoundary::Convective { h, ambient } => BoundaryCondition::Convective { h: *h, t_inf: *ambient },
            ThermalBoundary::Radiative { emissivity, ambient } => BoundaryCondition::Radiative { emissivity: *emissivity, t_inf: *ambient },
        };
        let cond = crate::thermal::adi::Conduction::new(&s.target.domain.grid(), ThermalParams::uniform(bc))?;
        Ok(ThermalStage { cond, curves: s.target.materials.iter().map(CaloricCurve::new).collect() })
    }

    /// Conduct for `duration` in `steps` implicit steps growing geometrically (ratio 1.5),
    /// so the steep gradients just after a pulse get short steps.
    pub fn cool(&mut self, st: &mut State, duration: f64, steps: usize) -> Result<(), StageError> {
        if duration <= 0.0 {
            return Ok(());
        }
        let r: f64 = 1.5;
        let n = steps.max(1) as i32;
        let dt0 = duration * (r - 1.0) / (r.powi(n) - 1.0);
        let mut t = 0.0;
        for k in 0..n {
            let dt = if k == n - 1 { duration - t } else { dt0 * r.powi(k) };
            self.run(st, dt)?;
            t += dt;
        }
        Ok(())
    }
}

impl Stage for ThermalStage {
    fn name(&self) -> &'static str {
        "thermal"
    }
    fn reads(&self) -> &'static [FieldId] {
        &[FieldId::Temperature, FieldId::Density]
    }
    fn writes(&self) -> &'static [FieldId] {
        &[FieldId::Energy, FieldId::Temperature]
    }
    fn dt_limit(&self, _state: &State) -> Option<DtLimit> {
        None
    }
    fn run(&mut self, st: &mut State, dt: f64) -> Result<(), StageError> {
        let g = st.grid.clone();
        let cm = transfer::cell_matter(&g, &st.particles, st.materials.len());
        let t_old = transfer::cell_average(&g, &st.particles, &st.particles.temperature, &cm.mass);
        let mut t_new = t_old.clone();
        let info = self.cond.step(&mut t_new, &cm.density, &cm.material, &st.materials, dt).map_err(StageError::Fatal)?;
        // energy change per cell from the caloric curve of its material
        let de: Vec<f64> = (0..g.cells())
            .map(|c| {
                let m = cm.material[c];
                if m == transfer::VACUUM {
                    0.0
                } else {
                    let cu = &self.curves[m as usize];
                    cm.mass[c] * (cu.energy(t_new[c]) - cu.energy(t_old[c]))
                }
            })
            .collect();
        transfer::add_cell_energy(&g, &mut st.particles, &cm.mass, &de);
        st.boundary_energy_loss += info.boundary_loss;
        // particles take the new cell temperature shift
        let p = &mut st.particles;
        for i in 0..p.len() {
            if let Some([a, b, c]) = g.cell_of([p.x[0][i], p.x[1][i], p.x[2][i]]) {
                let k = g.idx(a, b, c);
                p.temperature[i] += t_new[k] - t_old[k];
            }
        }
        Ok(())
    }
}
