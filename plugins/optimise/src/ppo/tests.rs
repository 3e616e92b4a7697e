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
    tch::manual_seed(0);
    let vs = nn::VarStore::new(Device::Cpu);
    let policy = ActorCritic::new(&vs.root(), 5, 3, &[64, 64], 0.0);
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
