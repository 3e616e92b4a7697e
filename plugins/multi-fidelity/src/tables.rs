//! The multi-fidelity tables in the lake (`trust_region`, `resolution_gain`), registered here so that
//! `wriggler tables` and `wriggler query` know them.

wriggler_lake::register_table!(
    "trust_region",
    "one row per iteration of optimiser/trust-region: step, attempt, iteration, radius and next radius, the centre's CFD and clone objectives, the proposal's clone and CFD objectives, the best sample's CFD objective, the clone's relative error on the proposal, the CFD-to-clone gain ratio and where it was measured (the point the CFD found best), what was accepted, the best CFD objective so far, CFD rollouts spent (the initial dataset's included), clone rollouts, the loss on the new gaits before and after fine-tuning, the clone and dataset after the iteration, seconds, the proposal's p01..p12",
    schema = crate::trust_region::trust_region_schema
);

wriggler_lake::register_table!(
    "resolution_gain",
    "one row per gait and CFD resolution of analysis/resolution-gain: step, gait, cells per body length, objective, the start gait's objective at that resolution, gain in percent, status and reason, rollout, p01..p12",
    schema = crate::resolution::resolution_gain_schema
);
