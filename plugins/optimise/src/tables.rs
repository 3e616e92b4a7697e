//! The optimisers' tables in the lake (`optimiser`, and BGPS's `episodes`, `ppo_updates`,
//! `bgps_candidates`) and the views over them, registered here so that `wriggler tables` and
//! `wriggler query` know them.

wriggler_lake::register_table!(
    "optimiser",
    "one row per gait an optimiser evaluated: step, optimiser, iteration, evaluation (rollouts spent so far), role (candidate or verify), solver, objective (displacement), best so far, accepted, status and reason, rollout, seconds, p01..p12, radius (a trust-region loop's trust radius, in normalised coordinates), members_spread (with a disagreement penalty: the ensemble members' standard deviation on the gait, each run alone; the objective is then penalised)",
    schema = crate::evaluate::optimiser_schema,
    added_columns = ["radius", "members_spread"]
);

wriggler_lake::register_table!(
    "episodes",
    "one row per RL episode of optimiser/bgps-ppo: step, iteration, kind (training or deterministic), episode, env, total steps, return (= displacement along the baseline's direction), length, baseline return, status and reason, seconds",
    schema = crate::bgps::episodes_schema
);

wriggler_lake::register_table!(
    "ppo_updates",
    "one row per PPO update of optimiser/bgps-ppo: step, iteration, update, total steps, policy and value loss, entropy, approximate KL, clip fraction, explained variance, action std, reward normaliser std, seconds",
    schema = crate::bgps::ppo_updates_schema
);

wriggler_lake::register_table!(
    "bgps_candidates",
    "one row per BGPS candidate: step, iteration, the mean-action episode's objective against the baseline's, its last step repeated from rest, the fit (RMS and residual RMS), the line-search points' objectives on the training solver, the chosen point, its verification and acceptance",
    schema = crate::bgps::bgps_candidates_schema
);

wriggler_lake::register_view!(wriggler_lake::View {
    name: "optimiser_progress",
    description: "one row per candidate gait an optimiser evaluated: run, step, optimiser, rollouts spent, objective, best so far, accepted, status",
    tables: &["optimiser"],
    query: "SELECT run, step, optimiser, iteration, evaluation AS rollouts_spent, objective, best, accepted, status \
            FROM optimiser WHERE role = 'candidate' ORDER BY run, step, evaluation",
});

wriggler_lake::register_view!(wriggler_lake::View {
    name: "bgps_iterations",
    description: "one row per BGPS iteration and episode kind: episodes, mean and best return against the baseline's",
    tables: &["episodes"],
    query: "SELECT run, step, iteration, kind, count(*) AS episodes, avg(return) AS mean_return, \
            max(return) AS best_return, max(baseline_return) AS baseline_return \
            FROM episodes GROUP BY run, step, iteration, kind ORDER BY run, step, iteration, kind",
});
