//! The Stage trait: one piece of physics in the time loop. A stage declares the fields
//! it reads and writes (so halos can be exchanged per stage) and its own limit on dt;
//! the stepper asks every stage for its limit, takes the smallest, and runs the stages
//! in plan order. A stage that finds a violation (negative density or energy, NaN)
//! returns `StageError::Violation` and the stepper retries the step with a smaller dt.

use crate::grid::Grid;
use crate::material::Material;
use crate::particles::Particles;

/// Fields a stage may read or write (for halo exchange and the plan printout).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum FieldId {
    Position,
    Size,
    Mass,
    Density,
    Energy,
    Pressure,
    SoundSpeed,
    Velocity,
    Temperature,
    StressDeviator,
    PlasticStrain,
    Porosity,
    Deposited,
}

/// A stage's limit on the next time step.
#[derive(Clone, Debug)]
pub struct DtLimit {
    /// Largest admissible dt (s).
    pub dt: f64,
    /// Which constraint, e.g. "cfl", "deposition".
    pub reason: String,
    /// Cell where the constraint is tightest.
    pub cell: Option<[usize; 3]>,
}

/// Why a stage refused a step.
#[derive(Debug, thiserror::Error)]
pub enum StageError {
    /// Recoverable: the stepper retries with a smaller dt.
    #[error("{what} in particle {particle} (cell {cell:?}) at t = {time:.6e} s: {state}")]
    Violation { what: String, particle: usize, cell: Option<[usize; 3]>, time: f64, state: String },
    /// Not recoverable by a smaller step.
    #[error("{0}")]
    Fatal(String),
}

/// The simulation state shared by all stages.
#[derive(Clone, Debug)]
pub struct State {
    pub grid: Grid,
    /// Materials by material index.
    pub materials: Vec<Material>,
    pub particles: Particles,
    /// Simulated time (s).
    pub time: f64,
    /// Accepted steps so far.
    pub step: u64,
    /// Index of the current pulse (0-based).
    pub pulse: usize,
    /// Beam energy put into matter so far (J).
    pub deposited_energy: f64,
    /// Beam energy carried out of the domain by rays so far (J).
    pub escaped_energy: f64,
    /// Specific energy deposited per cell, summed over pulses (J/kg): each deposit divided
    /// by the mass of the cell when it was made. Only if deposition runs. On a rank of a
    /// distributed state (`parallel::dist`) the cells of its box grid, filled on its own
    /// cells.
    pub deposited_per_cell: Option<Vec<f64>>,
    /// Net energy that crossed the outer boundary (J, positive = lost): radiation,
    /// convection, outflow. For the energy balance.
    pub boundary_energy_loss: f64,
}

impl State {
    /// A state at time zero, before any pulse: nothing deposited, escaped or lost.
    pub fn at_rest(grid: Grid, materials: Vec<Material>, particles: Particles) -> State {
        State { grid, materials, particles, time: 0.0, step: 0, pulse: 0, deposited_energy: 0.0, escaped_energy: 0.0, deposited_per_cell: None, boundary_energy_loss: 0.0 }
    }
}

/// One piece of physics in the loop.
pub trait Stage: Send {
    /// Short name, as in `[physics]`.
    fn name(&self) -> &'static str;
    /// Fields read.
    fn reads(&self) -> &'static [FieldId];
    /// Fields written.
    fn writes(&self) -> &'static [FieldId];
    /// Limit on the next dt (None: no limit).
    fn dt_limit(&self, state: &State) -> Option<DtLimit>;
    /// Advance the state by `dt`.
    fn run(&mut self, state: &mut State, dt: f64) -> Result<(), StageError>;
    /// Forget anything cached from the particle order (called when the stepper restores
    /// the particles after a rejected step).
    fn invalidate(&mut self) {}
    /// Pseudo-time on (the quasi-static relaxation between pulses) or off: a stage whose
    /// model is a rate in real time (damage kinetics) must not integrate it over the
    /// relaxation's pseudo-time, whose transient is not a physical history.
    fn set_pseudo_time(&mut self, _on: bool) {}
    /// Nodal dynamic relaxation (`solver::relax`) on or off: the stage carries its node
    /// velocities from step to step instead of rebuilding them from the particles, and
    /// leaves the particle velocities alone. Returns false if the stage has no such mode
    /// (the relaxation then damps the particle velocities).
    fn carry_node_velocities(&mut self, _on: bool) -> bool {
        false
    }
    /// The node velocities carried (after `carry_node_velocities(true)`).
    fn carried_nodes(&mut self) -> Option<&mut super::relax::NodeMomentum> {
        None
    }
    /// What the stage caches between steps that its results depend on (saved in
    /// checkpoints so that a resumed run repeats the uninterrupted one bit for bit).
    fn cache(&self) -> Vec<u32> {
        Vec::new()
    }
    /// Restore [`Stage::cache`] after a restart.
    fn set_cache(&mut self, _cache: Vec<u32>) {}
}
