pub mod deposition;
pub mod hydro;
pub mod strength;
pub mod thermal;
pub mod thermal_ranks;
