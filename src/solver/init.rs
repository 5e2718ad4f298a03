//! The initial particle state from the scene's bodies: one particle per cell per body
//! (METHOD.md §2: a particle is initially a cube equal to a grid cell). A cell cut by a
//! body surface gets a particle of the body's volume fraction (from 4³ sub-samples),
//! centred on the centroid of the inside samples, so a body's volume and mass are right
//! to the sampling resolution.

use crate::grid::Grid;
use crate::material::eos::{self, Eos, EosModel};
use crate::particles::Particles;
use crate::scene::{Body, Scene};

/// Sub-samples per axis for cut cells.
const SUB: usize = 4;

/// Inside fraction and centroid offset of body `b` in the cell (i, j, k).
fn cell_cover(g: &Grid, b: &Body, i: usize, j: usize, k: usize) -> Option<(f64, [f64; 3])> {
    let lo = [g.origin[0] + i as f64 * g.dx[0], g.origin[1] + j as f64 * g.dx[1], g.origin[2] + k as f64 * g.dx[2]];
    let mut inside = 0usize;
    let mut cen = [0.0; 3];
    for a in 0..SUB {
        for bb in 0..SUB {
            for c in 0..SUB {
                let p = [
                    lo[0] + (a as f64 + 0.5) / SUB as f64 * g.dx[0],
                    lo[1] + (bb as f64 + 0.5) / SUB as f64 * g.dx[1],
                    lo[2] + (c as f64 + 0.5) / SUB as f64 * g.dx[2],
                ];
                if b.shape.contains(p) {
                    inside += 1;
                    for q in 0..3 {
                        cen[q] += p[q];
                    }
                }
            }
        }
    }
    if inside == 0 {
        return None;
    }
    let f = inside as f64 / (SUB * SUB * SUB) as f64;
    Some((f, [cen[0] / inside as f64, cen[1] / inside as f64, cen[2] / inside as f64]))
}

fn cell_range(g: &Grid, b: &Body) -> [(usize, usize); 3] {
    let (lo, hi) = b.shape.bounds();
    let mut r = [(0, 0); 3];
    for a in 0..3 {
        let l = ((lo[a] - g.origin[a]) / g.dx[a]).floor().max(0.0) as usize;
        let h = (((hi[a] - g.origin[a]) / g.dx[a]).ceil().max(0.0) as usize).min(g.n[a]);
        r[a] = (l.min(g.n[a]), h);
    }
    r
}

/// Number of particles the scene starts with.
pub fn count_particles(s: &Scene) -> usize {
    let g = s.target.domain.grid();
    let mut n = 0;
    let mut claimed = vec![0.0f64; g.cells()];
    for b in &s.target.bodies {
        let r = cell_range(&g, b);
        for k in r[2].0..r[2].1 {
            for j in r[1].0..r[1].1 {
                for i in r[0].0..r[0].1 {
                    if let Some((f, _)) = cell_cover(&g, b, i, j, k) {
                        let c = g.idx(i, j, k);
                        let f = f.min(1.0 - claimed[c]);
                        if f > 1e-9 {
                            claimed[c] += f;
                            n += 1;
                        }
                    }
                }
            }
        }
    }
    n
}

/// Specific internal energy at density `rho` where `q(eval(ρ, e))` reaches `target`, by
/// bisection from the EOS's energy floor (q must rise with e at fixed ρ: T always, p for
/// every model with Γ > 0).
fn energy_where(eos: &EosModel, rho: f64, target: f64, q: impl Fn(&crate::material::eos::EosState) -> f64, rel: f64) -> f64 {
    let mut lo = eos.min_energy(rho);
    let mut hi = lo.abs().max(1.0) * 2.0 + 1e3;
    while q(&eos.eval(rho, hi)) < target && hi < 1e18 {
        hi = hi * 2.0 + 1e3;
    }
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if q(&eos.eval(rho, mid)) < target {
            lo = mid
        } else {
            hi = mid
        }
        if hi - lo <= rel * hi.abs().max(1.0) {
            break;
        }
    }
    0.5 * (lo + hi)
}

/// Specific internal energy at density `rho` giving temperature `t` (J/kg).
pub fn energy_for_temperature(eos: &EosModel, rho: f64, t: f64) -> f64 {
    energy_where(eos, rho, t, |s| s.t, 1e-13)
}

/// Specific internal energy at density `rho` giving pressure `p` (J/kg).
pub fn energy_for_pressure(eos: &EosModel, rho: f64, p: f64) -> f64 {
    energy_where(eos, rho, p, |s| s.p, 1e-14)
}

/// Build the EOS of every material of the scene.
pub fn build_eos(s: &Scene) -> Result<Vec<EosModel>, String> {
    s.target.materials.iter().map(|m| eos::build(&m.eos, m)).collect()
}

/// Fill the particle store from the bodies (earlier bodies win shared cells).
pub fn particles(s: &Scene, eos: &[EosModel]) -> Particles {
    particles_in(s, eos, None)
}

/// [`particles`] of the cells inside `region` only (whole-grid cell ranges; None: every
/// cell), in the same order as those particles appear in the whole store: a rank of a
/// distributed run builds its box and ghost layers without the whole state.
pub fn particles_in(s: &Scene, eos: &[EosModel], region: Option<&[std::ops::Range<usize>; 3]>) -> Particles {
    let g = s.target.domain.grid();
    let mut p = Particles::default();
    // the volume fraction of each cell of the region claimed by the bodies so far (a
    // rank builds its box: the array spans the box, not the whole grid)
    let reg = region.cloned().unwrap_or_else(|| std::array::from_fn(|a| 0..g.n[a]));
    let (rx, ry) = (reg[0].len(), reg[1].len());
    let at = |i: usize, j: usize, k: usize| (i - reg[0].start) + rx * ((j - reg[1].start) + ry * (k - reg[2].start));
    let mut claimed = vec![0.0f64; reg.iter().map(|x| x.len()).product()];
    let vcell = g.cell_volume();
    for (bi, b) in s.target.bodies.iter().enumerate() {
        let m = &s.target.materials[b.material_index];
        let e_model = &eos[b.material_index];
        let rho = b.initial.density.unwrap_or(m.density);
        let e_int = if let Some(e) = b.initial.specific_energy {
            e
        } else if let Some(pr) = b.initial.pressure {
            energy_for_pressure(e_model, rho, pr)
        } else {
            energy_for_temperature(e_model, rho, b.initial.temperature)
        };
        let st = e_model.eval(rho, e_int);
        let u = b.initial.velocity;
        let ke = 0.5 * (u[0] * u[0] + u[1] * u[1] + u[2] * u[2]);
        let mut r = cell_range(&g, b);
        if let Some(reg) = region {
            for a in 0..3 {
                r[a] = (r[a].0.max(reg[a].start), r[a].1.min(reg[a].end).max(r[a].0.max(reg[a].start)));
            }
        }
        for k in r[2].0..r[2].1 {
            for j in r[1].0..r[1].1 {
                for i in r[0].0..r[0].1 {
                    let Some((f, cen)) = cell_cover(&g, b, i, j, k) else { continue };
                    let c = at(i, j, k);
                    let f = f.min(1.0 - claimed[c]);
                    if f <= 1e-9 {
                        continue;
                    }
                    claimed[c] += f;
                    let full = f >= 1.0 - 1e-12;
                    let x = if full { g.cell_center(i, j, k) } else { cen };
                    let s3 = f.cbrt();
                    p.body.push(bi as u16);
                    p.material.push(b.material_index as u16);
                    for a in 0..3 {
                        p.x[a].push(x[a]);
                        p.h[a].push(g.dx[a] * s3);
                        p.u[a].push(u[a]);
                    }
                    p.mass.push(rho * vcell * f);
                    p.rho.push(rho);
                    p.e.push(e_int + ke);
                    p.p.push(st.p);
                    p.c.push(st.c);
                    p.temperature.push(st.t);
                }
            }
        }
    }
    p
}
