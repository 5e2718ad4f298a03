//! Scenes: a target plus a beam plus what to compute.
//!
//! `load` reads a scene from files (or the built-in default), applies `--set`
//! overrides, checks everything and returns either a fully resolved [`Scene`] (every
//! default filled in, SI units) or every error found, each with file, line and column.
//! The keys are documented in the README's scene reference.

pub mod geometry;
pub mod read;
mod parse;

pub use geometry::{Primitive, Shape};
pub use read::Diag;
pub use parse::{beam_hits_any, bytes_per_cell_estimate, machine_memory_bytes, transverse_frame};

use crate::grid::Boundary;
use crate::material::Material;
use crate::verdict::CriteriaSpec;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The built-in default target (Super-FRS-like graphite slab), compiled in.
pub const DEFAULT_TARGET: &str = include_str!("../../targets/superfrs-graphite.toml");
/// The built-in default beam (1 GeV/u U-238 fast extraction), compiled in.
pub const DEFAULT_BEAM: &str = include_str!("../../beams/u238-1gev-fast.toml");

/// Where a scene comes from.
#[derive(Clone, Debug)]
pub enum SceneInput {
    /// The built-in default scene.
    Default,
    /// A scene file (with `target`/`beam` paths or inline tables).
    Scene(PathBuf),
    /// A target file and an optional beam file.
    Files { target: PathBuf, beam: Option<PathBuf> },
    /// Scene text (e.g. a sweep's inline base) with the folder its paths are relative to.
    Text { name: String, text: String, dir: PathBuf },
}

/// Domain of the grid.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Domain {
    /// Lower corner (m).
    pub min: [f64; 3],
    /// Upper corner (m).
    pub max: [f64; 3],
    /// Cell size along x, y, z (m).
    pub cell: [f64; 3],
    /// Boundary per axis.
    pub boundary: [Boundary; 3],
}

impl Domain {
    /// Cell counts (rounded to the nearest whole cell).
    pub fn counts(&self) -> [usize; 3] {
        let mut n = [0; 3];
        for a in 0..3 {
            n[a] = (((self.max[a] - self.min[a]) / self.cell[a]).round() as usize).max(1);
        }
        n
    }
    /// The grid of this domain.
    pub fn grid(&self) -> crate::grid::Grid {
        let n = self.counts();
        let mut dx = [0.0; 3];
        for a in 0..3 {
            dx[a] = (self.max[a] - self.min[a]) / n[a] as f64;
        }
        let mut g = crate::grid::Grid::new(self.min, dx, n);
        g.boundary = self.boundary;
        g
    }
}

/// Initial state of a body (validation problems set density, pressure, velocity).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Initial {
    /// Temperature (K), default 300 K.
    pub temperature: f64,
    /// Density (kg/m³); None: the material's reference density.
    pub density: Option<f64>,
    /// Pressure (Pa); sets the internal energy through the EOS when given.
    pub pressure: Option<f64>,
    /// Specific internal energy (J/kg) above the reference state; overrides temperature.
    pub specific_energy: Option<f64>,
    /// Velocity (m/s).
    pub velocity: [f64; 3],
}

/// One body of the target.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Body {
    pub name: String,
    /// Material name (resolved into `Target::materials`).
    pub material: String,
    /// Index into `Target::materials`.
    pub material_index: usize,
    pub shape: Shape,
    pub initial: Initial,
}

/// Cooling of outer surfaces.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "boundary", rename_all = "lowercase")]
pub enum ThermalBoundary {
    Insulated,
    /// Fixed temperature (K).
    Fixed { temperature: f64 },
    /// h (T − T∞), h in W/m²/K.
    Convective { h: f64, ambient: f64 },
    /// ε σ (T⁴ − T∞⁴); emissivity None: the material's ε(T).
    Radiative { emissivity: Option<f64>, ambient: f64 },
}

/// A point where time histories are recorded.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Probe {
    pub name: String,
    /// Position (m).
    pub at: [f64; 3],
}

/// The target: geometry, materials, cooling, safety criteria, probes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Target {
    pub name: String,
    pub domain: Domain,
    pub bodies: Vec<Body>,
    /// Materials used by the bodies, by material index.
    pub materials: Vec<Material>,
    pub thermal: ThermalBoundary,
    pub criteria: CriteriaSpec,
    pub probes: Vec<Probe>,
}

pub use crate::beam::{BunchProfile, PlaneSpec};

/// The pulse train.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Pulses {
    pub count: usize,
    /// Time between pulses (s).
    pub period: f64,
    /// Per-pulse beam offsets (m), cycled; empty: none.
    pub offsets: Vec<[f64; 3]>,
    /// Rotating wheel: rotation of the hit point about an axis per pulse.
    pub rotation: Option<Rotation>,
}

/// A rotation of the target (or beam spot) about an axis between pulses.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Rotation {
    /// A point on the axis (m).
    pub center: [f64; 3],
    /// Axis direction (unit).
    pub axis: [f64; 3],
    /// Angle per pulse (rad).
    pub angle: f64,
}

/// The ion beam from the final focusing optics.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Beam {
    pub name: String,
    /// Ion name, e.g. "U-238".
    pub ion: String,
    /// Charge state (default: fully stripped, Z).
    pub charge: Option<u32>,
    /// Kinetic energy per nucleon (J/u).
    pub energy_per_u: f64,
    pub ions_per_bunch: f64,
    pub profile: BunchProfile,
    /// Bunch duration (s) (FWHM for Gaussian).
    pub duration: f64,
    /// Reference plane origin where rays start (m).
    pub origin: [f64; 3],
    /// Unit direction.
    pub direction: [f64; 3],
    pub x: PlaneSpec,
    pub y: PlaneSpec,
    /// Relative rms momentum spread (-).
    pub momentum_spread: f64,
    pub pulses: Pulses,
}

/// A module switch: "auto" | true | false.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Switch {
    Auto,
    On,
    Off,
}

/// Requested modules.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Physics {
    pub deposition: Switch,
    pub hydro: Switch,
    pub strength: Switch,
    pub damage: Switch,
    pub thermal: Switch,
}

/// Numerical settings (`[numerics]`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Numerics {
    /// CFL number on (c + |u|)/Δx (default 0.4).
    pub cfl: f64,
    /// End of the dynamic phase of each pulse (s); None: bunch + 2 acoustic transits.
    pub end_time: Option<f64>,
    /// Rays per bunch; None: from the grid so that axis noise < 1 %.
    pub rays: Option<usize>,
    /// Cell size override (m), applied to all axes.
    pub resolution: Option<f64>,
    /// Linear artificial viscosity coefficient Q_l (default 0.2).
    pub q_linear: f64,
    /// Quadratic artificial viscosity coefficient Q_q (default 1.5).
    pub q_quadratic: f64,
    /// Christensen's monotonic limiter on the artificial viscosity: q acts in shocks, not
    /// in smooth compression such as convergent flow (`hydro::christensen_psi`). Default false,
    /// as in the validation cases (`HydroParams`): what runs by default is what is validated.
    pub q_limiter: bool,
    /// Directional compression viscosity (`hydro::DirectionalQ`): q acts along the density
    /// gradient on the normal strain rate, not on ∇·u. Default false.
    pub q_directional: bool,
    /// Linear viscosity coefficient in expansion Q_e (`hydro::expansion_viscosity`, with
    /// Christensen's limiter); None: 1.0 when strength or damage runs (it damps the
    /// tension ringing behind release fronts that would fracture early), 0 otherwise.
    pub q_expansion: Option<f64>,
    /// Retries of a rejected step, each halving dt (default 8).
    pub max_retries: usize,
    /// Ring-down criterion: the dynamic phase ends when the kinetic energy falls below
    /// this fraction of its peak (default 0.01), if before `end_time`.
    pub ringdown_fraction: f64,
    /// Cyclic steady state: relative pulse-to-pulse change of the peak temperature and
    /// residual stress below which pulsing is extrapolated (default 1e-3).
    pub steady_tolerance: f64,
    /// Implicit thermal steps between pulses (default 20).
    pub thermal_steps: usize,
    /// Pulses whose dynamic phase (hydro, strength, damage) is simulated: the first
    /// `dynamic_pulses` and the last; the others deposit their energy and conduct it only
    /// (their stresses are not computed). Default 2.
    pub dynamic_pulses: usize,
    /// Between pulses (when strength runs): `Auto` brings the target to quasi-static
    /// equilibrium with its temperature field by damped dynamic relaxation
    /// (`solver::relax`) after every simulated pulse and before the next simulated one;
    /// `Off` only lets each particle expand freely to zero pressure. Default `Auto`.
    #[serde(default)]
    pub quasi_static: QuasiStaticMode,
    /// Velocity damping time τ_d of the relaxation (s); None: T_0/(4π) with T_0 = 2L/c_L
    /// of the largest body extent L at its longitudinal elastic speed.
    #[serde(default)]
    pub damping_time: Option<f64>,
    /// The relaxation ends when the kinetic energy is below this fraction of its peak
    /// (default 1e-8: the out-of-balance displacement falls to 1e-4 of its start).
    #[serde(default = "default_quasi_static_tolerance")]
    pub quasi_static_tolerance: f64,
    /// Step cap of one relaxation; reaching it is reported (default 20000).
    #[serde(default = "default_quasi_static_max_steps")]
    pub quasi_static_max_steps: usize,
}

fn default_quasi_static_tolerance() -> f64 {
    1e-8
}

fn default_quasi_static_max_steps() -> usize {
    20000
}

/// `numerics.quasi_static`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum QuasiStaticMode {
    #[default]
    Auto,
    Off,
}

/// What to write (`[output]`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct OutputSpec {
    /// Field names for results.h5; empty: all the run has.
    pub fields: Vec<String>,
    /// Snapshot times (s) within the first pulse's dynamic phase.
    pub snapshots: Vec<f64>,
    /// Output folder; None: reports/<scene name>/.
    pub dir: Option<PathBuf>,
}

/// A fully resolved scene.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Scene {
    pub name: String,
    pub target: Target,
    pub beam: Option<Beam>,
    pub physics: Physics,
    pub numerics: Numerics,
    pub output: OutputSpec,
    /// Folder relative paths are resolved against.
    #[serde(skip)]
    pub dir: PathBuf,
}

impl Scene {
    /// The resolved scene as TOML text (every default filled in).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).unwrap_or_else(|e| format!("# cannot render scene: {e}\n"))
    }
}

/// Load and resolve a scene. All errors are returned at once.
pub fn load(input: &SceneInput, overrides: &[String]) -> Result<Scene, Vec<Diag>> {
    parse::load(input, overrides)
}

/// Render errors, one per line.
pub fn format_diags(d: &[Diag]) -> String {
    let mut s = String::new();
    for x in d {
        s.push_str(&x.to_string());
        s.push('\n');
    }
    s
}
