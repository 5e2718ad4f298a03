//! `fpic check SCENE`: the fully resolved scene, the plan with reasons, sizes, memory and
//! step estimates. Exit 2 with every error located when the scene is bad.

use super::SceneArgs;
use crate::scene::Scene;
use crate::solver::Plan;
use clap::Args;

#[derive(Args, Debug)]
pub struct CheckArgs {
    #[command(flatten)]
    pub scene: SceneArgs,
    /// Show the domain decomposition for N MPI ranks.
    #[arg(long)]
    pub ranks: Option<usize>,
}

/// The summary `fpic check` prints after the resolved scene.
pub fn summary(s: &Scene, plan: &Plan) -> String {
    let g = s.target.domain.grid();
    let cells = g.cells();
    let mut out = String::new();
    out += "# modules\n";
    for d in &plan.decisions {
        out += &format!("#   {:<10} {:<3}  {}\n", d.module, if d.on { "on" } else { "off" }, d.reason);
    }
    out += &format!("# grid: {} x {} x {} = {} cells of {:.4} x {:.4} x {:.4} mm\n", g.n[0], g.n[1], g.n[2], cells, g.dx[0] * 1e3, g.dx[1] * 1e3, g.dx[2] * 1e3);
    let filled = crate::solver::init::count_particles(s);
    out += &format!("# particles: {filled} (one per filled cell per body)\n");
    let bpc = crate::scene::bytes_per_cell_estimate(s);
    out += &format!("# memory estimate: {:.1} MiB ({:.0} bytes per cell)\n", cells as f64 * bpc / 1048576.0, bpc);
    let est = crate::solver::estimate(s, plan);
    out += &format!("# time: dynamic phase {:.3e} s per pulse, dt ≈ {:.3e} s (CFL {} on c = {:.0} m/s), about {} steps per pulse\n", est.end_time, est.dt, s.numerics.cfl, est.c_max, est.steps);
    if let Some(b) = &s.beam {
        out += &format!("# beam: {} rays per bunch; {}\n", est.rays, est.ray_note);
        out += &format!("# pulses: {} every {:.3e} s\n", b.pulses.count, b.pulses.period);
    }
    out
}

pub fn main(a: CheckArgs) -> i32 {
    if !crate::parallel::world().is_root() {
        return 0;
    }
    let s = match a.scene.load() {
        Ok(s) => s,
        Err(code) => return code,
    };
    let plan = Plan::new(&s);
    println!("# fpic check: resolved scene `{}` (every default filled in, SI units)", s.name);
    print!("{}", s.to_toml());
    print!("{}", summary(&s, &plan));
    if let Some(r) = a.ranks {
        print!("{}", crate::parallel::slab::describe(&s.target.domain.grid(), r, &plan, crate::solver::init::count_particles(&s)));
        if plan.hydro {
            let g = s.target.domain.grid();
            // the initial particles per cell (by the cell of the centre)
            let mut n = vec![0u32; g.cells()];
            if let Ok(eos) = crate::solver::init::build_eos(&s) {
                let p = crate::solver::init::particles(&s, &eos);
                for i in 0..p.len() {
                    let c: [usize; 3] = std::array::from_fn(|a| (((p.x[a][i] - g.origin[a]) / g.dx[a]).floor().max(0.0) as usize).min(g.n[a] - 1));
                    n[g.idx(c[0], c[1], c[2])] += 1;
                }
            }
            print!("{}", crate::parallel::dist::describe(&g, r, &n, plan.strength, plan.damage));
        }
    }
    0
}
