//! Physics checks of the three tasks (TASKS.md), and determinism of episodes.
use ephe_envs::policy::{RBF_GRID, RbfGrid};
use ephe_envs::robot::RobotModel;
use ephe_envs::*;
use std::f64::consts::PI;

// ---------- pendulum ----------

#[test]
fn pendulum_conserves_energy_without_friction_or_torque() {
    let mut env = Pendulum::new(PendulumConfig {
        friction: 0.0,
        max_speed: f64::INFINITY,
        ..Default::default()
    });
    env.reset_to([2.0, 1.0], 0);
    let e0 = env.energy();
    for _ in 0..1000 {
        env.step(0.0);
    }
    let drift = ((env.energy() - e0) / e0).abs();
    assert!(drift < 1e-6, "relative energy drift {drift:e}");
}

/// E = 1/2 m l^2 phidot^2 + m g l cos(phi) (phi = 0 upright, zero potential at the pivot),
/// written out here rather than taken from `Pendulum::energy`.
fn pendulum_energy(c: &PendulumConfig, [phi, phidot]: [f64; 2]) -> f64 {
    0.5 * c.mass * c.length.powi(2) * phidot.powi(2) + c.mass * c.gravity * c.length * phi.cos()
}

/// A pendulum of mass 0.7 kg and length 1.3 m (so that m l^2, m g l and g / l all differ
/// from m = l = 1's), no speed limit.
fn odd_pendulum(friction: f64) -> PendulumConfig {
    PendulumConfig {
        mass: 0.7,
        length: 1.3,
        friction,
        max_speed: f64::INFINITY,
        ..Default::default()
    }
}

#[test]
fn pendulum_conserves_energy_with_other_mass_and_length() {
    // dE/dt = m l^2 phidot phi'' - m g l sin(phi) phidot = 0 only if phi'' = (g / l) sin(phi):
    // a mass or length in the wrong place shows up as a drift.
    let config = odd_pendulum(0.0);
    let mut env = Pendulum::new(config.clone());
    env.reset_to([2.0, 1.0], 0);
    let e0 = pendulum_energy(&config, env.state());
    assert!(
        (env.energy() - e0).abs() < 1e-14,
        "{} vs {e0}",
        env.energy()
    );
    let mut max_drift: f64 = 0.0;
    for _ in 0..1000 {
        env.step(0.0);
        let e = pendulum_energy(&config, env.state());
        max_drift = max_drift.max(((e - e0) / e0).abs());
    }
    // RK4 at 5 ms drifts by about 6e-10 over these 20 s.
    assert!(max_drift < 1e-8, "relative energy drift {max_drift:e}");
}

#[test]
fn pendulum_torque_does_its_work() {
    // With friction off, dE/dt = u phidot, so under a constant torque the energy changes by
    // u (phi(t) - phi(0)); above the limit the torque is clipped to u_max = 5 N m.
    for (action, applied) in [(1.5, 1.5), (-0.8, -0.8), (8.0, 5.0), (-20.0, -5.0)] {
        let config = odd_pendulum(0.0);
        let mut env = Pendulum::new(config.clone());
        let start = [2.0, 1.0];
        env.reset_to(start, 0);
        let e0 = pendulum_energy(&config, start);
        for step in 0..50 {
            env.step(action);
            let s = env.state();
            let work = applied * (s[0] - start[0]);
            let change = pendulum_energy(&config, s) - e0;
            assert!(
                (change - work).abs() < 1e-8 * (1.0 + work.abs()),
                "u = {action}, step {step}: energy change {change} vs work {work}"
            );
        }
        // The torque did measurable work (the check is not 0 = 0).
        let work = applied * (env.state()[0] - start[0]);
        assert!(work.abs() > 0.5, "u = {action}: work {work}");
    }
}

#[test]
fn pendulum_friction_dissipates_mu_phidot_squared() {
    // With u = 0, dE/dt = -mu phidot^2 <= 0: the energy falls at every step, and by
    // mu * integral(phidot^2 dt) in total (Simpson's rule over finely sampled phidot).
    let mu = 0.05;
    let config = PendulumConfig {
        dt: 0.002,
        substeps: 1,
        ..odd_pendulum(mu)
    };
    let mut env = Pendulum::new(config.clone());
    env.reset_to([2.0, 1.0], 0);
    let e0 = pendulum_energy(&config, env.state());
    let mut speeds = vec![env.state()[1]];
    let mut e_prev = e0;
    for step in 0..1000 {
        env.step(0.0);
        let e = pendulum_energy(&config, env.state());
        assert!(e < e_prev, "step {step}: energy rose from {e_prev} to {e}");
        e_prev = e;
        speeds.push(env.state()[1]);
    }
    // Simpson over 1000 intervals of h = 2 ms.
    let h = config.dt;
    let sq: Vec<f64> = speeds.iter().map(|w| w * w).collect();
    let k = sq.len() - 1;
    let inner: f64 = (1..k)
        .map(|i| if i % 2 == 1 { 4.0 * sq[i] } else { 2.0 * sq[i] })
        .sum();
    let integral = h / 3.0 * (sq[0] + inner + sq[k]);
    let dissipated = mu * integral;
    let lost = e0 - e_prev;
    assert!(dissipated > 0.1, "{dissipated}");
    assert!(
        ((lost - dissipated) / dissipated).abs() < 1e-8,
        "energy lost {lost} vs mu * integral(phidot^2) {dissipated}"
    );
}

#[test]
fn pendulum_step_is_rk4_of_the_stated_ode() {
    // One control period (4 RK4 substeps of 5 ms, zero-order hold) of
    // m l^2 phi'' = -mu phi' + m g l sin(phi) + u, integrated here independently, with every
    // term on and m, l != 1.
    let config = odd_pendulum(0.3);
    let (m, l, g, mu) = (config.mass, config.length, config.gravity, config.friction);
    let u = 2.0;
    let f = |x: [f64; 2]| {
        [
            x[1],
            (-mu * x[1] + m * g * l * x[0].sin() + u) / (m * l * l),
        ]
    };
    let mut x = [1.0, 0.5];
    let h = config.dt / config.substeps as f64;
    for _ in 0..config.substeps {
        let k1 = f(x);
        let k2 = f([x[0] + 0.5 * h * k1[0], x[1] + 0.5 * h * k1[1]]);
        let k3 = f([x[0] + 0.5 * h * k2[0], x[1] + 0.5 * h * k2[1]]);
        let k4 = f([x[0] + h * k3[0], x[1] + h * k3[1]]);
        x = std::array::from_fn(|i| x[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]));
    }
    let mut env = Pendulum::new(config);
    env.reset_to([1.0, 0.5], 0);
    let s = env.step(u).observation;
    for i in 0..2 {
        assert!((s[i] - x[i]).abs() < 1e-13, "{s:?} vs {x:?}");
    }
    // Independently of RK4: over a short step h = 0.1 ms the state follows the Taylor
    // expansion of the ODE, phi(h) = phi + h phidot + h^2/2 a and
    // phidot(h) = phidot + h a + h^2/2 a', a = phi'' from the right-hand side and
    // a' = (-mu a + m g l cos(phi) phidot) / (m l^2); the remainder is O(h^3) ~ 1e-12.
    let short = PendulumConfig {
        dt: 1e-4,
        substeps: 1,
        ..odd_pendulum(0.3)
    };
    let (phi, phidot) = (1.0f64, 0.5);
    let a = f([phi, phidot])[1];
    let a_dot = (-mu * a + m * g * l * phi.cos() * phidot) / (m * l * l);
    let h = short.dt;
    let mut env = Pendulum::new(short);
    env.reset_to([phi, phidot], 0);
    let s = env.step(u).observation;
    let taylor = [
        phi + h * phidot + 0.5 * h * h * a,
        phidot + h * a + 0.5 * h * h * a_dot,
    ];
    for i in 0..2 {
        assert!((s[i] - taylor[i]).abs() < 1e-10, "{s:?} vs {taylor:?}");
    }
}

#[test]
fn pendulum_hanging_at_rest_stays_at_rest() {
    let mut env = Pendulum::new(PendulumConfig::default());
    env.reset_to([PI, 0.0], 0);
    for _ in 0..1000 {
        let s = env.step(0.0);
        assert!(!s.terminated);
    }
    let [phi, phidot] = env.state();
    assert!(
        (phi - PI).abs() < 1e-9 && phidot.abs() < 1e-9,
        "{phi} {phidot}"
    );
}

#[test]
fn pendulum_reward_is_one_upright_and_in_unit_interval() {
    let mut env = Pendulum::new(PendulumConfig::default());
    env.reset_to([0.0, 0.0], 0);
    assert_eq!(env.step(0.0).reward, 1.0);
    for k in 0..200 {
        let phi = -7.0 + 0.07 * k as f64;
        let phidot = -12.0 + 0.12 * k as f64;
        let r = env.reward(&[phi, phidot], 5.0 * (k as f64 / 100.0 - 1.0));
        assert!(r > 0.0 && r <= 1.0, "{r}");
    }
    // The angle is wrapped: one full turn away is upright again.
    assert!((env.reward(&[2.0 * PI, 0.0], 0.0) - 1.0).abs() < 1e-15);
}

#[test]
fn pendulum_terminates_at_four_pi_rad_per_second() {
    let mut env = Pendulum::new(PendulumConfig::default());
    env.reset_to([0.0, 4.0 * PI - 0.05], 0);
    let s = env.step(5.0);
    assert!(s.terminated && !s.truncated, "{s:?}");
    assert!(s.observation[1].abs() >= 4.0 * PI);
    // Just below the limit, falling slowly: no termination.
    env.reset_to([PI, 1.0], 0);
    assert!(!env.step(0.0).terminated);
    // The terminating step's reward counts and the episode stops there.
    let task = Task::Pendulum(PendulumConfig::default());
    let ep = task
        .episode_from(&[100.0; 256], &[0.0, 4.0 * PI - 0.3], 0, true)
        .unwrap();
    assert_eq!(ep.end, EndReason::Terminated);
    let tr = ep.trajectory.unwrap();
    assert_eq!(tr.rewards.len(), ep.steps);
    assert!(tr.final_state[1].abs() >= 4.0 * PI);
    assert!(tr.states.iter().all(|s| s[1].abs() < 4.0 * PI));
}

#[test]
fn rbf_features_match_the_256_exponential_definition() {
    for (phi, phidot) in [
        (0.3, -1.0),
        (-3.1, 6.0),
        (7.0, 0.0),
        (PI, -2.0 * PI),
        (-PI, 12.0),
    ] {
        let f = RbfPolicy::features(phi, phidot);
        let phi_w = ephe_envs::pendulum::wrap_angle(phi);
        for i in 0..RBF_GRID {
            for j in 0..RBF_GRID {
                let direct = (-(phi_w - RbfGrid::angle_centre(i)).powi(2)
                    / (2.0 * RbfGrid::ANGLE_WIDTH.powi(2))
                    - (phidot - RbfGrid::velocity_centre(j)).powi(2)
                        / (2.0 * RbfGrid::VELOCITY_WIDTH.powi(2)))
                .exp();
                assert!((f[i * RBF_GRID + j] - direct).abs() <= 1e-12, "{i} {j}");
            }
        }
    }
    assert!((RbfGrid::angle_centre(0) + PI).abs() < 1e-14);
    assert!((RbfGrid::angle_centre(15) - PI).abs() < 1e-14);
    assert!((RbfGrid::velocity_centre(15) - 2.0 * PI).abs() < 1e-14);
    // theta . Phi through the bilinear form equals the flat dot product.
    let theta: Vec<f64> = (0..256)
        .map(|k| ((k * 37) % 19) as f64 / 19.0 - 0.5)
        .collect();
    let p = RbfPolicy::new(&theta, 5.0);
    let f = RbfPolicy::features(1.1, -2.3);
    let flat: f64 = theta.iter().zip(&f).map(|(t, x)| t * x).sum();
    assert!((p.activation(1.1, -2.3) - flat).abs() < 1e-12);
}

/// The recurrence of `RbfAxis::features` against one exponential per feature, relative to
/// the feature, over each axis's whole range (the angle's [-pi, pi), the velocity's
/// (-4 pi, 4 pi) where an episode runs): within 2e-14 where a feature is above 0.1 and 3e-14
/// above 1e-3 (there the direct formula is exact to an ulp or two; measured 1.3e-14 and
/// 1.7e-14), within 3e-13 over the whole range (the direct formula's own argument, up to 250, is
/// rounded at 3e-14; measured 1.4e-13).
#[test]
fn rbf_recurrence_is_within_rounding_of_one_exponential_per_feature() {
    let (angle, velocity) = RbfGrid::axes();
    let cases = [
        (angle, -PI, 2.0 * PI, RbfGrid::ANGLE_WIDTH, 0),
        (velocity, -4.0 * PI, 8.0 * PI, RbfGrid::VELOCITY_WIDTH, 1),
    ];
    let (mut worst_top, mut worst_large, mut worst) = (0.0f64, 0.0f64, 0.0f64);
    for (axis, lo, span, width, which) in cases {
        for n in 0..=4000 {
            let x = lo + span * n as f64 / 4000.0;
            let g = axis.features(x);
            for (k, gk) in g.iter().enumerate() {
                let centre = if which == 0 {
                    RbfGrid::angle_centre(k)
                } else {
                    RbfGrid::velocity_centre(k)
                };
                let direct = (-(x - centre).powi(2) / (2.0 * width * width)).exp();
                let rel = (gk - direct).abs() / direct;
                worst = worst.max(rel);
                if direct > 1e-3 {
                    worst_large = worst_large.max(rel);
                }
                if direct > 0.1 {
                    worst_top = worst_top.max(rel);
                }
            }
        }
    }
    assert!(worst_top <= 2e-14, "{worst_top:e}");
    assert!(worst_large <= 3e-14, "{worst_large:e}");
    assert!(worst <= 3e-13, "{worst:e}");
}

// ---------- cart-pole ----------

const LQR: [f64; 4] = [10.0, 11.1, 66.3, 17.2];

#[test]
fn cartpole_at_rest_stays_at_rest() {
    let mut env = CartPole::new(CartPoleConfig {
        noise_xdot: 0.0,
        noise_thetadot: 0.0,
        ..Default::default()
    });
    env.reset_to([0.0; 4], 0);
    for _ in 0..1000 {
        env.step(0.0);
    }
    assert_eq!(env.state(), [0.0; 4]);
}

#[test]
fn cartpole_is_mirror_symmetric() {
    let env = CartPole::new(CartPoleConfig::default());
    for (s, u) in [
        ([0.1, -0.3, 0.2, 0.5], 3.0),
        ([-1.0, 0.7, -0.6, -2.0], -7.5),
    ] {
        let a = env.euler_step(s, u);
        let b = env.euler_step(s.map(|x| -x), -u);
        for i in 0..4 {
            assert!((a[i] + b[i]).abs() < 1e-15, "{a:?} {b:?}");
        }
    }
}

#[test]
fn cartpole_signs_lean_and_push_toward_plus_x() {
    let env = CartPole::new(CartPoleConfig::default());
    let falls = env.euler_step([0.0, 0.0, 0.1, 0.0], 0.0);
    assert!(falls[3] > 0.0, "theta > 0 falls further toward +x");
    let pushed = env.euler_step([0.0; 4], 1.0);
    assert!(
        pushed[1] > 0.0 && pushed[3] < 0.0,
        "u > 0 accelerates the cart toward +x"
    );
}

#[test]
fn cartpole_lqr_balances_every_evaluation_start() {
    let task = Task::cartpole();
    let ev = task.evaluate(&LQR).unwrap();
    assert_eq!(ev.successes, 10, "{ev:?}");
    // TASKS.md says "about 989" for these (rounded) gains. This code gives 991.16895935837,
    // and so does an independent Python implementation of TASKS.md section 2 (Gymnasium's
    // equations, Euler in its order, the 10 evaluation starts): 991.1689593583682. Pinned to
    // 1e-6, far below what any change of the dynamics, reward, starts or termination would
    // move it by, far above rounding.
    assert!((ev.mean - 991.168_959_358_37).abs() < 1e-6, "{ev:?}");
    // And with the dynamics noise on, from random starts: it always balances; the noise
    // (0.01 m/s on xdot each step) sometimes leaves the cart just outside the 5 cm target.
    let mut hits = 0;
    for seed in 0..40 {
        let ep = task.episode(&LQR, seed).unwrap();
        assert!(ep.steps == 1000 && ep.ret > 900.0, "{seed}: {ep:?}");
        hits += ep.success as usize;
    }
    eprintln!("noisy LQR episodes in the target region: {hits} of 40");
    assert!(hits >= 20, "{hits} of 40");
}

#[test]
fn cartpole_zero_gains_fail() {
    let task = Task::cartpole();
    let ev = task.evaluate(&[0.0; 4]).unwrap();
    assert_eq!(ev.successes, 0);
    assert!(!ev.success);
    let ep = task.episode(&[0.0; 4], 3).unwrap();
    assert_eq!(ep.end, EndReason::Terminated);
    assert!(ep.steps < 1000);
}

// ---------- robot ----------

fn deg(x: f64) -> f64 {
    x.to_degrees()
}

fn quiet_robot() -> Robot {
    Robot::new(RobotConfig {
        observation_noise: 0.0,
        ..Default::default()
    })
}

#[test]
fn robot_with_zero_torque_rests_on_its_bumper_at_60_deg() {
    let mut env = quiet_robot();
    env.reset(0);
    for _ in 0..1000 {
        env.step(0.0);
        assert!((deg(env.state()[0]) - 60.0).abs() < 0.5);
    }
    // Dropped from 40 deg it settles at 60 deg.
    env.reset_to([40f64.to_radians(), 0.0, 0.0, 0.0], 0);
    for _ in 0..1000 {
        env.step(0.0);
    }
    assert!(
        (deg(env.state()[0]) - 60.0).abs() < 0.5,
        "{}",
        deg(env.state()[0])
    );
}

#[test]
fn bumper_never_pulls_toward_the_ground() {
    let m = RobotModel::new(&RobotConfig::default());
    for k in -200..=200 {
        let phi = (k as f64 * 0.6).to_radians();
        for phidot in [-20.0, -5.0, -1.0, 0.0, 1.0, 5.0, 20.0] {
            let tau = m.bumper_torque(phi, phidot);
            assert!(
                tau * phi.signum() <= 0.0,
                "phi {phi} phidot {phidot}: {tau}"
            );
            if phi.abs() <= 30f64.to_radians() {
                assert_eq!(tau, 0.0);
            }
        }
    }
    // At rest on the bumper it balances gravity exactly.
    let rest = 60f64.to_radians();
    assert!((m.bumper_torque(rest, 0.0) + m.mgl * rest.sin()).abs() < 1e-15);
}

#[test]
fn constant_full_push_cannot_stand_it_up() {
    let mut env = quiet_robot();
    env.reset(0);
    let mut min_phi = f64::INFINITY;
    for _ in 0..1000 {
        env.step(0.07);
        min_phi = min_phi.min(deg(env.state()[0]));
    }
    assert!(min_phi > 20.0, "reached {min_phi} deg");
    assert!(
        (min_phi - 24.7).abs() < 1.0,
        "TASKS.md: about 24.7 deg, got {min_phi}"
    );
}

#[test]
fn exact_cpg_keeps_its_amplitude_without_input() {
    // beta = 0: no input; omega = 11.7 near the bounce frequency.
    let mut c = SwitchingController::new(&[0.0, 0.0, 0.0, 0.0, 45.0, 11.7, 0.0], 0.02, 0.07);
    c.set_cpg_state(0.03, -0.04);
    for _ in 0..100_000 {
        c.advance_cpg(123.0);
    }
    let (x, y) = c.cpg_state();
    assert!(((x * x + y * y).sqrt() - 0.05).abs() < 1e-12, "{x} {y}");
}

#[test]
fn cpg_input_matches_the_continuous_solution() {
    // From rest with constant input b = beta phidot: x = b sin(w t) / w,
    // y = -b (1 - cos(w t)) / w; after n exact steps, t = n dt.
    for omega in [11.7, 0.0, -3.0] {
        let mut c = SwitchingController::new(&[0.0, 0.0, 0.0, 0.0, 45.0, omega, 2.0], 0.02, 0.07);
        for _ in 0..37 {
            c.advance_cpg(0.5);
        }
        let (t, b) = (37.0 * 0.02, 1.0);
        let (ex, ey) = if omega == 0.0 {
            (b * t, 0.0)
        } else {
            (
                b * (omega * t).sin() / omega,
                -b * (1.0 - (omega * t).cos()) / omega,
            )
        };
        let (x, y) = c.cpg_state();
        assert!(
            (x - ex).abs() < 1e-12 && (y - ey).abs() < 1e-12,
            "{omega}: {x} {y} vs {ex} {ey}"
        );
    }
}

#[test]
fn switching_controller_switches_and_saturates() {
    let mut c = SwitchingController::new(&[1.0, 0.0, 0.0, 0.0, 30.0, 10.0, 1.0], 0.02, 0.07);
    let u = c.act(&[0.05, 0.0, 0.0, 0.0]);
    assert_eq!((u, c.mode()), (0.05, 0));
    let u = c.act(&[1.0, 0.0, 0.0, 0.0]);
    assert_eq!(c.mode(), 1);
    assert!(u.abs() <= 0.07);
    let u = c.act(&[0.4, 0.0, 0.0, 0.0]);
    assert_eq!((u, c.mode()), (0.07, 0), "stabilizer output saturated");
    c.reset();
    assert_eq!(c.cpg_state(), (0.0, 0.0));
}

#[test]
fn zero_parameters_never_stand_the_robot_up() {
    let task = Task::robot();
    let ev = task.evaluate(&[0.0; 7]).unwrap();
    assert_eq!(ev.successes, 0);
    let ep = task.episode_recorded(&[0.0; 7], 1).unwrap();
    let tr = ep.trajectory.unwrap();
    assert!(tr.states.iter().all(|s| deg(s[0].abs()) > 20.0));
}

#[test]
fn robot_fixture_stands_up_and_balances() {
    let params: Vec<f64> =
        serde_json::from_str(include_str!("fixtures/robot_standing.json")).unwrap();
    let ev = Task::robot().evaluate(&params).unwrap();
    assert!(ev.successes >= 9, "{ev:?}");
    // And on fresh noise seeds too.
    let fresh = (0..10)
        .filter(|&s| Task::robot().episode(&params, 500 + s).unwrap().success)
        .count();
    assert!(fresh >= 9, "{fresh} of 10");
}

// ---------- determinism and errors ----------

#[test]
fn same_seed_same_episode_different_seed_different_noise() {
    let lqr_like = [0.5, 0.05, 0.01, 0.02, 40.0, 11.7, 10.0];
    for (task, params) in [
        (Task::cartpole(), LQR.to_vec()),
        (Task::robot(), lqr_like.to_vec()),
        (Task::pendulum(), vec![0.1; 256]),
    ] {
        let a = task.episode_recorded(&params, 11).unwrap();
        let b = task.episode_recorded(&params, 11).unwrap();
        assert_eq!(a, b, "{}", task.name());
        let c = task.episode_recorded(&params, 12).unwrap();
        assert_ne!(a.trajectory, c.trajectory, "{}", task.name());
    }
}

#[test]
fn bad_parameters_are_rejected_with_the_expected_size() {
    let e = Task::robot().episode(&[0.0; 6], 0).unwrap_err();
    assert_eq!(
        e.to_string(),
        "task robot takes 7 parameters (k1, k2, k3, k4, phi_s_deg, omega, beta), but 6 were given"
    );
    let e = Task::cartpole()
        .evaluate(&[0.0, f64::NAN, 0.0, 0.0])
        .unwrap_err();
    assert!(matches!(e, EnvError::NonFiniteParam { index: 1, .. }));
    assert!(
        Task::pendulum()
            .episode(&[0.0; 4], 0)
            .unwrap_err()
            .to_string()
            .contains("256")
    );
    assert!("walker".parse::<TaskKind>().is_err());
}

#[test]
fn absurd_gains_keep_returns_finite() {
    for task in [Task::cartpole(), Task::robot()] {
        let mut p = vec![1e300; task.dim()];
        p[1] = -1e300;
        let ep = task.episode(&p, 0).unwrap();
        assert!(
            ep.ret.is_finite() && ep.ret >= 0.0,
            "{}: {}",
            task.name(),
            ep.ret
        );
    }
}

/// Far off the grid (a start given by hand) the recurrence's features stay finite and
/// tiny, as one exponential per feature makes them: x is clamped 20 spacings beyond the
/// end centres, where every feature is below exp(-200).
#[test]
fn rbf_features_far_off_the_grid_are_finite_and_tiny() {
    let (angle, velocity) = RbfGrid::axes();
    for x in [-1e6, -200.0, -80.0, -40.0, 40.0, 85.0, 100.0, 200.0, 1e6] {
        for g in [velocity.features(x), angle.features(x)] {
            assert!(
                g.iter().all(|v| v.is_finite() && *v >= 0.0 && *v < 1e-80),
                "{x}: {g:?}"
            );
        }
    }
    let theta = vec![1.0; 256];
    let p = RbfPolicy::new(&theta, 5.0);
    assert!(p.activation(0.0, 200.0).abs() < 1e-60);
}
