//! The batched pendulum, cart-pole and robot against their C anchors in the same process
//! (issue 21, item 4): `cargo bench -p ephe-envs --features c-anchor --bench c_anchor`.
//!
//! For each task three kernels run the same episodes of 1,000 steps in lockstep (16 lanes, the
//! robot's 8): the
//! Rust kernel ([`Task::episodes_batch`]), `anchor/<task>.c` with the Rust kernel's own
//! arithmetic (`c_same_math`, no fused operations), and the same C with the platform's
//! vector math library and fused operations allowed (`c_libmvec`). Before timing, the first
//! C kernel's returns, steps and successes must equal the Rust kernel's bit for bit (else
//! the bench stops: the two would not be computing the same thing), and the libmvec
//! kernel's largest difference from them is printed. The cart-pole and the robot are the
//! quiet ones (their noise comes from the library's random streams, which the C does not
//! port).

// The C kernels are called through FFI; this bench is their only caller.
#![allow(unsafe_code)]

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use ephe_envs::batch::{CARTPOLE_LANES, PENDULUM_LANES as LANES, ROBOT_LANES};
use ephe_envs::policy::RBF_GRID;
use ephe_envs::robot::RobotModel;
use ephe_envs::*;
use std::hint::black_box;

// anchor/pendulum.c and anchor/cartpole.c are written for 16 lanes: their buffers are these.
const _: () = assert!(
    LANES == 16 && CARTPOLE_LANES == 16,
    "the C anchors step 16 lanes"
);

/// `config` of anchor/pendulum.c.
#[repr(C)]
struct AnchorConfig {
    mass: f64,
    length: f64,
    gravity: f64,
    friction: f64,
    max_torque: f64,
    dt: f64,
    substeps: i64,
    max_steps: i64,
    max_speed: f64,
    q0: f64,
    q1: f64,
    r: f64,
    window: i64,
    angle: f64,
}

type Kernel = unsafe extern "C" fn(
    *const AnchorConfig,
    *const f64,
    *const f64,
    *const f64,
    *mut f64,
    *mut i64,
    *mut i32,
    *mut i32,
);

/// Declares the C kernels, all of them of the `Kernel` signature.
macro_rules! kernels {
    ($($name:ident),*) => {
        unsafe extern "C" {
            $(
                fn $name(
                    c: *const AnchorConfig,
                    theta: *const f64,
                    phi0: *const f64,
                    phidot0: *const f64,
                    ret: *mut f64,
                    steps: *mut i64,
                    terminated: *mut i32,
                    success: *mut i32,
                );
            )*
        }
    };
}

kernels!(pendulum_same_math, pendulum_libm);

/// One C chunk's inputs: the config, theta in the kernel's [i][j][lane] layout, the starts.
struct Inputs {
    config: AnchorConfig,
    theta: Vec<f64>,
    phi0: [f64; LANES],
    phidot0: [f64; LANES],
}

impl Inputs {
    fn new(c: &PendulumConfig, params: &[f64], seeds: &[u64]) -> Inputs {
        let mut theta = vec![0.0; RBF_GRID * RBF_GRID * LANES];
        for i in 0..RBF_GRID * RBF_GRID {
            theta[i * LANES..(i + 1) * LANES].fill(params[i]);
        }
        let (mut phi0, mut phidot0) = ([0.0; LANES], [0.0; LANES]);
        for (l, &seed) in seeds.iter().enumerate() {
            [phi0[l], phidot0[l]] = Pendulum::new(c.clone()).reset(seed);
        }
        Inputs {
            config: AnchorConfig {
                mass: c.mass,
                length: c.length,
                gravity: c.gravity,
                friction: c.friction,
                max_torque: c.max_torque,
                dt: c.dt,
                substeps: c.substeps as i64,
                max_steps: c.max_steps as i64,
                max_speed: c.max_speed,
                q0: c.q[0],
                q1: c.q[1],
                r: c.r,
                window: task::PENDULUM_SUCCESS_WINDOW as i64,
                angle: task::PENDULUM_SUCCESS_ANGLE,
            },
            theta,
            phi0,
            phidot0,
        }
    }

    /// (return, steps, terminated, success) per lane.
    fn run(&self, kernel: Kernel) -> Vec<Outcome> {
        let mut ret = [0.0; LANES];
        let mut steps = [0i64; LANES];
        let (mut term, mut ok) = ([0i32; LANES], [0i32; LANES]);
        // SAFETY: every pointer is to a live buffer of the length the C kernel reads or
        // writes (LANES values; theta GRID * GRID * LANES), and the kernel keeps none.
        unsafe {
            kernel(
                &self.config,
                self.theta.as_ptr(),
                self.phi0.as_ptr(),
                self.phidot0.as_ptr(),
                ret.as_mut_ptr(),
                steps.as_mut_ptr(),
                term.as_mut_ptr(),
                ok.as_mut_ptr(),
            );
        }
        (0..LANES)
            .map(|l| (ret[l], steps[l] as usize, term[l] != 0, ok[l] != 0))
            .collect()
    }
}

/// Stops the bench unless the same-arithmetic C kernel's (return, steps, terminated,
/// success) equal the Rust kernel's bit for bit in every lane; prints the libmvec kernel's
/// largest relative difference in a return.
fn compare(name: &str, rust: &[Outcome], same: &[Outcome], libm: &[Outcome]) {
    for (l, (r, s)) in rust.iter().zip(same).enumerate() {
        assert!(
            r.0.to_bits() == s.0.to_bits() && (r.1, r.2, r.3) == (s.1, s.2, s.3),
            "{name}, lane {l}: Rust {r:?} and C {s:?} differ; the anchor must compute what the Rust kernel does"
        );
    }
    let worst = rust
        .iter()
        .zip(libm)
        .map(|(r, m)| (r.0 - m.0).abs() / r.0.abs().max(1e-300))
        .fold(0.0f64, f64::max);
    let steps: usize = rust.iter().map(|r| r.1).sum();
    println!(
        "{name}: C (same arithmetic) equals Rust bit for bit in all {} lanes ({steps} steps); libmvec's largest relative difference in a return {worst:.1e}",
        rust.len()
    );
}

/// Times the Rust kernel and the two C builds of one task, `lanes` episodes of 1,000 steps
/// each call, in one criterion group.
fn time_three(
    c: &mut Criterion,
    group: &str,
    lanes: usize,
    rust: impl Fn() -> f64,
    same_math: impl Fn() -> f64,
    libmvec: impl Fn() -> f64,
) {
    let mut g = c.benchmark_group(group);
    g.sample_size(30);
    g.throughput(Throughput::Elements(1000 * lanes as u64));
    g.bench_function("rust", |b| b.iter(|| black_box(rust())));
    g.bench_function("c_same_math", |b| b.iter(|| black_box(same_math())));
    g.bench_function("c_libmvec", |b| b.iter(|| black_box(libmvec())));
    g.finish();
}

/// One lane's (return, steps, terminated, success).
type Outcome = (f64, usize, bool, bool);

/// The Rust kernel's outcomes of `params` in every lane from `seeds`.
fn rust_outcomes(task: &Task, params: &[f64], seeds: &[u64]) -> Vec<Outcome> {
    let refs: Vec<&[f64]> = vec![params; seeds.len()];
    task.episodes_batch(&refs, seeds)
        .unwrap()
        .into_iter()
        .map(|e| (e.ret, e.steps, e.end == EndReason::Terminated, e.success))
        .collect()
}

/// The bench's policies: all zeros (the `episodes_batched_1000_steps` bench's) and one with
/// torques that swing the pendulum and saturate (both tanh branches).
fn policies() -> [(&'static str, Vec<f64>); 2] {
    let swinging = (0..256)
        .map(|k| 0.3 * (((k * 37) % 19) as f64 - 9.0))
        .collect();
    [("zero", vec![0.0; 256]), ("swinging", swinging)]
}

fn anchor(c: &mut Criterion) {
    let task = Task::pendulum();
    let Task::Pendulum(config) = &task else {
        unreachable!()
    };
    let seeds: Vec<u64> = (0..LANES as u64).collect();
    for (name, params) in policies() {
        let inputs = Inputs::new(config, &params, &seeds);
        let rust = rust_outcomes(&task, &params, &seeds);
        compare(
            name,
            &rust,
            &inputs.run(pendulum_same_math),
            &inputs.run(pendulum_libm),
        );
    }
    let (_, params) = &policies()[0];
    let inputs = Inputs::new(config, params, &seeds);
    let refs: Vec<&[f64]> = vec![params.as_slice(); LANES];
    time_three(
        c,
        "pendulum_c_anchor",
        LANES,
        || task.episodes_batch(&refs, &seeds).unwrap()[0].ret,
        || inputs.run(pendulum_same_math)[0].0,
        || inputs.run(pendulum_libm)[0].0,
    );
}

/// `config` of anchor/cartpole.c.
#[repr(C)]
struct CartPoleAnchorConfig {
    gravity: f64,
    cart_mass: f64,
    pole_mass: f64,
    half_length: f64,
    dt: f64,
    x_limit: f64,
    theta_limit: f64,
    q: [f64; 4],
    r: f64,
    target: f64,
    /// Negative: no limit.
    max_force: f64,
    max_steps: i64,
}

type CartPoleKernel = unsafe extern "C" fn(
    *const CartPoleAnchorConfig,
    *const f64,
    *const f64,
    *mut f64,
    *mut i64,
    *mut i32,
    *mut i32,
);

unsafe extern "C" {
    fn cartpole_same_math(
        c: *const CartPoleAnchorConfig,
        k: *const f64,
        s: *const f64,
        ret: *mut f64,
        steps: *mut i64,
        terminated: *mut i32,
        success: *mut i32,
    );
    fn cartpole_libm(
        c: *const CartPoleAnchorConfig,
        k: *const f64,
        s: *const f64,
        ret: *mut f64,
        steps: *mut i64,
        terminated: *mut i32,
        success: *mut i32,
    );
}

/// One cart-pole C chunk's inputs: the config, the gains and the starts, [4][lane] each.
struct CartPoleInputs {
    config: CartPoleAnchorConfig,
    gains: [f64; 4 * LANES],
    starts: [f64; 4 * LANES],
}

impl CartPoleInputs {
    fn new(c: &CartPoleConfig, gains: &[f64], seeds: &[u64]) -> CartPoleInputs {
        let (mut k, mut s) = ([0.0; 4 * LANES], [0.0; 4 * LANES]);
        for (l, &seed) in seeds.iter().enumerate() {
            let start = CartPole::new(c.clone()).reset(seed);
            for i in 0..4 {
                k[i * LANES + l] = gains[i];
                s[i * LANES + l] = start[i];
            }
        }
        CartPoleInputs {
            config: CartPoleAnchorConfig {
                gravity: c.gravity,
                cart_mass: c.cart_mass,
                pole_mass: c.pole_mass,
                half_length: c.half_length,
                dt: c.dt,
                x_limit: c.x_limit,
                theta_limit: c.theta_limit,
                q: c.q,
                r: c.r,
                target: c.target,
                max_force: c.max_force.unwrap_or(-1.0),
                max_steps: c.max_steps as i64,
            },
            gains: k,
            starts: s,
        }
    }

    fn run(&self, kernel: CartPoleKernel) -> Vec<Outcome> {
        let mut ret = [0.0; LANES];
        let mut steps = [0i64; LANES];
        let (mut term, mut ok) = ([0i32; LANES], [0i32; LANES]);
        // SAFETY: every pointer is to a live buffer of the length the C kernel reads or
        // writes (LANES values; the gains and starts 4 * LANES), and the kernel keeps none.
        unsafe {
            kernel(
                &self.config,
                self.gains.as_ptr(),
                self.starts.as_ptr(),
                ret.as_mut_ptr(),
                steps.as_mut_ptr(),
                term.as_mut_ptr(),
                ok.as_mut_ptr(),
            );
        }
        (0..LANES)
            .map(|l| (ret[l], steps[l] as usize, term[l] != 0, ok[l] != 0))
            .collect()
    }
}

fn cartpole_anchor(c: &mut Criterion) {
    let task = Task::cartpole().quiet();
    let Task::Cartpole(config) = &task else {
        unreachable!()
    };
    let seeds: Vec<u64> = (0..LANES as u64).collect();
    // The LQR gains of the bench `episode_1000_steps` (balanced for all 1,000 steps), and
    // no force at all (the pole falls: the termination path).
    let lqr = vec![10.0, 11.1, 66.3, 17.2];
    for (name, gains) in [
        ("cartpole lqr", lqr.clone()),
        ("cartpole falling", vec![0.0; 4]),
    ] {
        let inputs = CartPoleInputs::new(config, &gains, &seeds);
        let rust = rust_outcomes(&task, &gains, &seeds);
        compare(
            name,
            &rust,
            &inputs.run(cartpole_same_math),
            &inputs.run(cartpole_libm),
        );
    }
    let inputs = CartPoleInputs::new(config, &lqr, &seeds);
    let refs: Vec<&[f64]> = vec![lqr.as_slice(); LANES];
    time_three(
        c,
        "cartpole_c_anchor",
        LANES,
        || task.episodes_batch(&refs, &seeds).unwrap()[0].ret,
        || inputs.run(cartpole_same_math)[0].0,
        || inputs.run(cartpole_libm)[0].0,
    );
}

/// `config` of anchor/robot.c: RobotModel's constants, the config's, the success rule.
#[repr(C)]
struct RobotAnchorConfig {
    model: [f64; 10],
    dt: f64,
    max_torque: f64,
    q: [f64; 4],
    r: f64,
    limit: f64,
    substeps: i64,
    max_steps: i64,
    window: i64,
}

/// `controllers` of anchor/robot.c.
#[repr(C)]
struct RobotControllers {
    gains: [[f64; ROBOT_LANES]; 4],
    threshold: [f64; ROBOT_LANES],
    beta: [f64; ROBOT_LANES],
    cos: [f64; ROBOT_LANES],
    sin: [f64; ROBOT_LANES],
    input_x: [f64; ROBOT_LANES],
    input_y: [f64; ROBOT_LANES],
}

type RobotKernel = unsafe extern "C" fn(
    *const RobotAnchorConfig,
    *const RobotControllers,
    *const f64,
    *mut f64,
    *mut i64,
    *mut i32,
);

unsafe extern "C" {
    fn robot_same_math(
        c: *const RobotAnchorConfig,
        ctl: *const RobotControllers,
        x: *const f64,
        ret: *mut f64,
        steps: *mut i64,
        success: *mut i32,
    );
    fn robot_libm(
        c: *const RobotAnchorConfig,
        ctl: *const RobotControllers,
        x: *const f64,
        ret: *mut f64,
        steps: *mut i64,
        success: *mut i32,
    );
}

/// One robot C chunk's inputs.
struct RobotInputs {
    config: RobotAnchorConfig,
    controllers: RobotControllers,
    starts: [f64; 4 * ROBOT_LANES],
}

impl RobotInputs {
    fn new(c: &RobotConfig, params: &[Vec<f64>], seeds: &[u64]) -> RobotInputs {
        let m = RobotModel::new(c);
        let z = [0.0; ROBOT_LANES];
        let mut ctl = RobotControllers {
            gains: [z; 4],
            threshold: z,
            beta: z,
            cos: z,
            sin: z,
            input_x: z,
            input_y: z,
        };
        let mut starts = [0.0; 4 * ROBOT_LANES];
        for (l, (p, &seed)) in params.iter().zip(seeds).enumerate() {
            let (g, thr, beta, cos, sin, ix, iy) =
                SwitchingController::new(p, c.dt, c.max_torque).coefficients();
            for (row, gi) in ctl.gains.iter_mut().zip(g) {
                row[l] = gi;
            }
            (ctl.threshold[l], ctl.beta[l], ctl.cos[l], ctl.sin[l]) = (thr, beta, cos, sin);
            (ctl.input_x[l], ctl.input_y[l]) = (ix, iy);
            let start = Robot::new(c.clone()).reset(seed);
            for i in 0..4 {
                starts[i * ROBOT_LANES + l] = start[i];
            }
        }
        RobotInputs {
            config: RobotAnchorConfig {
                model: [
                    m.e11, m.mlr, m.e22, m.two_jm, m.mgl, m.fm, m.fw, m.phi_c, m.k_b, m.c_b,
                ],
                dt: c.dt,
                max_torque: c.max_torque,
                q: c.q,
                r: c.r,
                limit: c.success_angle_deg.to_radians(),
                substeps: c.substeps as i64,
                max_steps: c.max_steps as i64,
                window: c.success_window as i64,
            },
            controllers: ctl,
            starts,
        }
    }

    fn run(&self, kernel: RobotKernel) -> Vec<Outcome> {
        let mut ret = [0.0; ROBOT_LANES];
        let mut steps = [0i64; ROBOT_LANES];
        let mut ok = [0i32; ROBOT_LANES];
        // SAFETY: every pointer is to a live buffer of the length the C kernel reads or
        // writes (ROBOT_LANES values; the starts 4 * ROBOT_LANES), and the kernel keeps none.
        unsafe {
            kernel(
                &self.config,
                &self.controllers,
                self.starts.as_ptr(),
                ret.as_mut_ptr(),
                steps.as_mut_ptr(),
                ok.as_mut_ptr(),
            );
        }
        (0..ROBOT_LANES)
            .map(|l| (ret[l], steps[l] as usize, false, ok[l] != 0))
            .collect()
    }
}

fn robot_anchor(c: &mut Criterion) {
    let task = Task::robot().quiet();
    let Task::Robot(config) = &task else {
        unreachable!()
    };
    let seeds: Vec<u64> = (0..ROBOT_LANES as u64).collect();
    let standing: Vec<f64> =
        serde_json::from_str(include_str!("../tests/fixtures/robot_standing.json")).unwrap();
    // The standing controller of the step bench, its gains a little different in each lane;
    // and one that swings up and falls onto the bumpers (the CPG and the bumper torque).
    let lanes = |scale: f64| -> Vec<Vec<f64>> {
        (0..ROBOT_LANES)
            .map(|l| {
                let f = 1.0 + scale * l as f64;
                standing.iter().map(|p| p * f).collect()
            })
            .collect()
    };
    let falling: Vec<Vec<f64>> = (0..ROBOT_LANES)
        .map(|l| vec![0.5, 0.1, 0.01, 0.05, 40.0 + l as f64, 12.0, 10.0])
        .collect();
    for (name, params) in [("robot standing", lanes(0.01)), ("robot swinging", falling)] {
        let inputs = RobotInputs::new(config, &params, &seeds);
        let refs: Vec<&[f64]> = params.iter().map(Vec::as_slice).collect();
        let rust: Vec<Outcome> = task
            .episodes_batch(&refs, &seeds)
            .unwrap()
            .into_iter()
            .map(|e| (e.ret, e.steps, e.end == EndReason::Terminated, e.success))
            .collect();
        compare(
            name,
            &rust,
            &inputs.run(robot_same_math),
            &inputs.run(robot_libm),
        );
    }
    let params = lanes(0.01);
    let inputs = RobotInputs::new(config, &params, &seeds);
    let refs: Vec<&[f64]> = params.iter().map(Vec::as_slice).collect();
    time_three(
        c,
        "robot_c_anchor",
        ROBOT_LANES,
        || task.episodes_batch(&refs, &seeds).unwrap()[0].ret,
        || inputs.run(robot_same_math)[0].0,
        || inputs.run(robot_libm)[0].0,
    );
}

criterion_group!(benches, anchor, cartpole_anchor, robot_anchor);
criterion_main!(benches);
