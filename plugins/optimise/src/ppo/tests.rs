use super::policy::{ActorCritic, gaussian_entropy, gaussian_log_prob};
use super::*;

#[test]
fn clipped_surrogate_takes_the_pessimistic_side() {
    let adv = Tensor::from_slice(&[1.0f32, 1.0, -1.0, -1.0]);
    let ratio = Tensor::from_slice(&[1.5f32, 0.5, 1.5, 0.5]);
    // Positive advantage: min(1.5, 1.2) = 1.2 and min(0.5, 0.8) = 0.5; negative: min(-1.5, -1.2) = -1.5 and
    // min(-0.5, -0.8) = -0.8. Loss = -mean = -(1.2 + 0.5 - 1.5 - 0.8) / 4 = 0.15.
    let loss = clipped_surrogate(&adv, &ratio, 0.2).double_value(&[]);
    assert!((loss - 0.15).abs() < 1e-6, "{loss}");
    // Inside the clip range it is the plain surrogate.
    let r = Tensor::from_slice(&[1.1f32, 0.9]);
    let a = Tensor::from_slice(&[2.0f32, -3.0]);
    let plain = -(2.0 * 1.1 - 3.0 * 0.9) / 2.0;
    assert!((clipped_surrogate(&a, &r, 0.2).double_value(&[]) - plain).abs() < 1e-6);
}

#[test]
fn gaussian_log_prob_and_entropy_match_the_closed_form() {
    let mean = Tensor::from_slice(&[0.5f32, -1.0]).view([1, 2]);
    let log_std = Tensor::from_slice(&[0.3f32, -0.2]);
    let a = Tensor::from_slice(&[1.0f32, 0.0]).view([1, 2]);
    let got = gaussian_log_prob(&a, &mean, &log_std).double_value(&[0]);
    let want: f64 = [(1.0, 0.5, 0.3), (0.0, -1.0, -0.2)]
        .iter()
        .map(|&(x, m, ls): &(f64, f64, f64)| {
            let s = ls.exp();
            -(x - m).powi(2) / (2.0 * s * s) - ls - 0.5 * (2.0 * std::f64::consts::PI).ln()
        })
        .sum();
    assert!((got - want).abs() < 1e-5, "{got} vs {want}");
    let h = gaussian_entropy(&log_std).double_value(&[]);
    let want_h = 2.0 * (0.5 + 0.5 * (2.0 * std::f64::consts::PI).ln()) + 0.3 - 0.2;
    assert!((h - want_h).abs() < 1e-5);
}

#[test]
fn policy_starts_as_stable_baselines3_initialises_it() {
    let vs = nn::VarStore::new(Device::Cpu);
    let policy = ActorCritic::new(
        &vs.root(),
        5,
        3,
        &[64, 64],
        0.0,
        &mut ChaCha8Rng::seed_from_u64(0),
    );
    let vars = vs.variables();
    // Zero biases, zero log-std, orthogonal weights with the SB3 gains: W W^T = gain^2 I for a wide layer.
    for (name, t) in &vars {
        if name.ends_with(".bias") || name == "log_std" {
            assert_eq!(f64::try_from(t.abs().max()).unwrap(), 0.0, "{name}");
        }
    }
    let gram = |name: &str| {
        let w = &vars[name];
        w.matmul(&w.tr())
    };
    let head = gram("pi.head.weight");
    let eye = Tensor::eye(3, (Kind::Float, Device::Cpu));
    assert!(f64::try_from((head - &eye * 1e-4).abs().max()).unwrap() < 1e-6);
    let hidden = gram("pi.l1.weight");
    let eye64 = Tensor::eye(64, (Kind::Float, Device::Cpu));
    assert!(f64::try_from((hidden - &eye64 * 2.0).abs().max()).unwrap() < 1e-4);
    let obs = Tensor::zeros([2, 5], (Kind::Float, Device::Cpu));
    assert_eq!(policy.mean(&obs).size(), [2, 3]);
    assert_eq!(policy.value(&obs).size(), [2]);
}

#[test]
fn pendulum_follows_gymnasium_dynamics() {
    use env::Env;
    let mut p = pendulum::Pendulum::default();
    let obs = p.reset(0).unwrap();
    let (c, s, w) = (obs[0] as f64, obs[1] as f64, obs[2] as f64);
    let th = s.atan2(c);
    let t = p.step(&[1.0]).unwrap();
    let new_w = w + (15.0 * th.sin() + 3.0) * 0.05;
    assert!((t.observation[2] as f64 - new_w).abs() < 1e-5);
    let cost = th.powi(2) + 0.1 * w * w + 0.001;
    assert!((t.reward + cost).abs() < 1e-5);
}

/// Parity with stable-baselines3 on Pendulum-v1: the rl-baselines3-zoo hyperparameters (without gSDE) must
/// reach the swing-up-and-balance regime in 100k steps. A random policy scores about -1200 per episode and a
/// policy that swings up but cannot hold the pendulum about -700; one that balances from every start lies
/// above -400. Seed 0; the README reports several seeds.
#[test]
fn ppo_learns_to_swing_up_and_balance_the_pendulum() {
    let (policy, returns) = pendulum::train(&pendulum::zoo_config(), 100_000, 0).unwrap();
    let first: f64 = returns[..20].iter().sum::<f64>() / 20.0;
    let eval = pendulum::evaluate(&policy, 20, 10_000);
    assert!(
        first < -900.0,
        "the untrained policy already scores {first}"
    );
    assert!(
        eval > -400.0,
        "mean deterministic return {eval} after 100k steps"
    );
}

#[test]
fn a_policy_from_another_observation_layout_is_refused() {
    let config = PpoConfig {
        n_steps: 16,
        n_envs: 1,
        ..PpoConfig::default()
    };
    let make = || {
        let envs = VecEnv::new(vec![pendulum::Pendulum::default()], 0).unwrap();
        Ppo::new(&config, envs, 0).unwrap()
    };
    let mut trained = make();
    trained.iterate(&mut |_| {}).unwrap();
    let names: Vec<String> = ["cos", "sin", "thdot"].map(String::from).to_vec();
    let dir = tempfile::tempdir().unwrap();
    let json = trained
        .save(
            dir.path(),
            &trained.meta(names.clone(), serde_json::json!({})),
        )
        .unwrap();
    // Same layout: the weights come back and act the same.
    let mut again = make();
    again.load(&json, &names).unwrap();
    let obs = [0.3f32, -0.2, 0.5];
    assert_eq!(again.act(&obs), trained.act(&obs));
    // Another layout: refused, naming the file and both layouts.
    let other: Vec<String> = ["sin", "cos", "thdot"].map(String::from).to_vec();
    let err = make().load(&json, &other).unwrap_err();
    assert!(
        err.contains("policy.json") && err.contains("observes [cos, sin, thdot]"),
        "{err}"
    );
}

#[test]
fn learners_seeded_alike_agree_while_others_use_libtorch_randomness() {
    // Two learners with one seed, trained at the same time in two threads while a third thread reseeds and
    // draws from libtorch's process-wide generator, end bit-identical to one trained alone.
    let config = PpoConfig {
        n_steps: 64,
        batch_size: 32,
        n_epochs: 2,
        ..PpoConfig::default()
    };
    let train = |config: &PpoConfig| {
        let envs = VecEnv::new(vec![pendulum::Pendulum::default()], 5).unwrap();
        let mut ppo = Ppo::new(config, envs, 7).unwrap();
        let mut stats = Vec::new();
        for _ in 0..3 {
            stats.push(ppo.iterate(&mut |_| {}).unwrap());
        }
        (ppo.act(&[0.3, -0.2, 0.5]), stats)
    };
    let alone = train(&config);
    let stop = std::sync::atomic::AtomicBool::new(false);
    let (a, b) = std::thread::scope(|s| {
        s.spawn(|| {
            let mut k = 0;
            while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                tch::manual_seed(k);
                let _ = Tensor::randn([64], (Kind::Float, Device::Cpu));
                k += 1;
            }
        });
        let a = s.spawn(|| train(&config));
        let b = s.spawn(|| train(&config));
        let out = (a.join().unwrap(), b.join().unwrap());
        stop.store(true, std::sync::atomic::Ordering::Relaxed);
        out
    });
    assert_eq!(a, alone);
    assert_eq!(b, alone);
    // Another seed is another learner.
    let envs = VecEnv::new(vec![pendulum::Pendulum::default()], 5).unwrap();
    let other = Ppo::new(&config, envs, 8).unwrap();
    assert_ne!(other.act(&[0.3, -0.2, 0.5]), alone.0);
}

#[test]
fn reward_normalisation_divides_by_the_running_return_deviation() {
    // The running statistics match a direct computation over every discounted return seen (the prior's
    // weight of 1e-4 aside).
    let mut stats = RunningMeanStd::default();
    let xs: Vec<f64> = (0..50)
        .map(|k| (k as f64 * 0.37).sin() * 3.0 + 1.0)
        .collect();
    for chunk in xs.chunks(7) {
        stats.update(chunk);
    }
    let mean = xs.iter().sum::<f64>() / xs.len() as f64;
    let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / xs.len() as f64;
    assert!((stats.mean - mean).abs() < 1e-5 && (stats.var - var).abs() < 1e-4);

    // Rewards of 2 discounted by 0.5 in episodes of two steps: returns 2, 3, 2, 3. Each reward is divided by
    // the deviation of the returns seen so far (the first, alone, by almost nothing: clipped).
    let mut n = RewardNormaliser::new(1, 0.5);
    let scaled: Vec<f64> = [false, true, false, true]
        .iter()
        .map(|&done| n.scale(&[2.0], &[done])[0])
        .collect();
    assert_eq!(scaled[0], RewardNormaliser::CLIP);
    let deviation = |r: &[f64]| {
        let m = r.iter().sum::<f64>() / r.len() as f64;
        (r.iter().map(|x| (x - m).powi(2)).sum::<f64>() / r.len() as f64).sqrt()
    };
    for (k, seen) in [
        (1, &[2.0, 3.0][..]),
        (2, &[2.0, 3.0, 2.0]),
        (3, &[2.0, 3.0, 2.0, 3.0]),
    ] {
        let want = 2.0 / deviation(seen);
        assert!(
            (scaled[k] - want).abs() < 1e-3 * want,
            "step {k}: {} vs {want}",
            scaled[k]
        );
    }
}

#[test]
fn terminated_episodes_with_gamma_one_return_the_undiscounted_sum() {
    // One environment: an episode of three steps (rewards 1, 2, 3) that terminates, then a new one.
    let rewards = [1.0, 2.0, 3.0, 10.0];
    let values = [0.5, -0.3, 0.7, 0.2];
    let starts = [true, false, false, true];
    let (_, returns) = buffer::gae(&rewards, &values, &starts, &[4.0], &[false], 1.0, 1.0);
    assert_eq!(&returns[..3], &[6.0, 5.0, 3.0]);
    // The step of the running episode bootstraps from the last value.
    assert_eq!(returns[3], 14.0);
}

#[test]
fn shifting_the_action_mean_recentres_the_policy() {
    let envs = VecEnv::new(vec![pendulum::Pendulum::default()], 0).unwrap();
    let mut ppo = Ppo::new(&PpoConfig::default(), envs, 0).unwrap();
    let obs = [0.3f32, -0.2, 0.5];
    let before = ppo.act(&obs);
    ppo.shift_action_mean(&[0.25]).unwrap();
    let after = ppo.act(&obs);
    assert!((after[0] - (before[0] - 0.25)).abs() < 1e-6);
    assert!(ppo.shift_action_mean(&[0.1, 0.2]).is_err());
}
