//! The `wriggler` binary's crate: it links every plugin crate into the command line of `wriggler-cli`, which
//! names none of them. `inventory` only sees plugins whose crate is linked, and a crate the binary never
//! references can be dropped silently; this crate references each one, and [`PLUGIN_CRATES`] lets a test
//! prove that each of them registered its plugins. It also adds `wriggler doctor` (the linked libtorch).

mod doctor;

pub use wriggler_analysis as analysis;
pub use wriggler_clone as clone;
pub use wriggler_dataset as dataset;
pub use wriggler_gait as gait;
pub use wriggler_multi_fidelity as multi_fidelity;
pub use wriggler_optimise as optimise;
pub use wriggler_report as report;
pub use wriggler_solver_ib_lbm as ib_lbm;
pub use wriggler_solver_kinematic as kinematic;
pub use wriggler_solver_surrogate as surrogate;

/// Every crate that registers plugins.
pub const PLUGIN_CRATES: &[&str] = &[
    "wriggler-gait",
    "wriggler-solver-kinematic",
    "wriggler-solver-ib-lbm",
    "wriggler-analysis",
    "wriggler-dataset",
    "wriggler-clone",
    "wriggler-solver-surrogate",
    "wriggler-optimise",
    "wriggler-multi-fidelity",
    "wriggler-report",
];

/// Forces the linker to keep every plugin crate: call it once before reading the registry.
pub fn link_all() {
    std::hint::black_box((
        std::any::type_name::<gait::Parametric>(),
        std::any::type_name::<kinematic::KinematicPlugin>(),
        std::any::type_name::<ib_lbm::IbLbmPlugin>(),
        std::any::type_name::<analysis::Summary>(),
        std::any::type_name::<dataset::CfdSweep>(),
        std::any::type_name::<clone::LstmPlugin>(),
        std::any::type_name::<surrogate::SurrogatePlugin>(),
        std::any::type_name::<optimise::BgpsPlugin>(),
        std::any::type_name::<multi_fidelity::TrustRegionPlugin>(),
        std::any::type_name::<report::ReportPlugin>(),
    ));
}
