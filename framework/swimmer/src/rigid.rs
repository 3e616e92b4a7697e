//! The rigid-body equations shared by every solver (kinematic, CFD, surrogate): M dU/dt = F, dH/dt = T with
//! H = I(t) Omega, the deformation carrying no angular momentum by construction; and the world placement and
//! velocity of the deforming outline.

use crate::{Shape, Vector2};
use serde::{Deserialize, Serialize};

/// Serde for `Vector2<f64>` as `[x, y]`, so the state serialises without nalgebra's serde feature.
mod vec2 {
    use nalgebra::Vector2;
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    pub fn serialize<S: Serializer>(v: &Vector2<f64>, serializer: S) -> Result<S::Ok, S::Error> {
        [v.x, v.y].serialize(serializer)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(
        deserializer: D,
    ) -> Result<Vector2<f64>, D::Error> {
        let [x, y] = <[f64; 2]>::deserialize(deserializer)?;
        Ok(Vector2::new(x, y))
    }
}

/// Position, heading and momenta of the swimmer's shape frame in the world (per unit depth).
///
/// Two angular rates differ while the body deforms: `angular_velocity` Omega = H / I is the rigid rotation
/// of the mass about the COM, while the shape frame (attached to the head segment) turns at
/// `heading_rate` = Omega - frame_spin, because the deformation itself turns the head relative to the mass.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RigidState {
    /// COM, world (m).
    #[serde(with = "vec2")]
    pub position: Vector2<f64>,
    /// COM velocity (m/s).
    #[serde(with = "vec2")]
    pub velocity: Vector2<f64>,
    /// World angle of the shape frame x axis = direction the head points (rad).
    pub heading: f64,
    /// d heading / dt (rad/s).
    pub heading_rate: f64,
    /// Rigid angular velocity Omega = H / I (rad/s).
    pub angular_velocity: f64,
    /// H about the COM (kg m^2/s per unit depth).
    pub angular_momentum: f64,
}

impl RigidState {
    /// At rest at `position` (m) with the head pointing at `heading` (rad): no velocity, no angular momentum,
    /// heading rate 0. For a body that starts deforming, follow with [`RigidState::with_shape`] so the heading
    /// rate matches the initial shape's frame spin.
    pub fn at_rest(position: Vector2<f64>, heading: f64) -> Self {
        Self {
            position,
            velocity: Vector2::zeros(),
            heading,
            heading_rate: 0.0,
            angular_velocity: 0.0,
            angular_momentum: 0.0,
        }
    }

    /// This state with Omega = H / I and heading_rate = Omega - frame_spin recomputed for `shape`, so that the
    /// first trapezoid step of the heading starts from the true rate.
    pub fn with_shape(mut self, shape: &Shape) -> Self {
        self.angular_velocity = self.angular_momentum / shape.inertia;
        self.heading_rate = self.angular_velocity - shape.frame_spin;
        self
    }

    /// Rotates a shape-frame direction into the world (no translation).
    pub fn rotate(&self, v: &Vector2<f64>) -> Vector2<f64> {
        let (sin, cos) = self.heading.sin_cos();
        Vector2::new(cos * v.x - sin * v.y, sin * v.x + cos * v.y)
    }

    /// Maps a shape-frame point (m, relative to the COM) to the world (m).
    pub fn to_world(&self, p: &Vector2<f64>) -> Vector2<f64> {
        self.position + self.rotate(p)
    }

    /// Advance by dt under hydrodynamic force (N per unit depth) and torque about the COM, with `shape` the body
    /// at the END of the step (I and frame_spin change with the deformation). Second-order in dt for the
    /// heading (trapezoid on heading_rate).
    ///
    /// U += F/M dt; X += (U_old + U_new)/2 dt; H += T dt; Omega = H / I_end;
    /// heading_rate = Omega - frame_spin_end; heading += (heading_rate_old + heading_rate_new)/2 dt. With a
    /// force and torque constant over the step the translation is exact.
    pub fn advance(&mut self, force: Vector2<f64>, torque: f64, dt: f64, shape: &Shape) {
        let old_velocity = self.velocity;
        self.velocity += force / shape.mass * dt;
        self.position += 0.5 * (old_velocity + self.velocity) * dt;
        self.angular_momentum += torque * dt;
        self.angular_velocity = self.angular_momentum / shape.inertia;
        let old_rate = self.heading_rate;
        self.heading_rate = self.angular_velocity - shape.frame_spin;
        self.heading += 0.5 * (old_rate + self.heading_rate) * dt;
    }

    /// World velocity of every outline point (m/s): U + Omega x r + R(heading) u_def, with r the world offset
    /// of the point from the COM. `out` is cleared and refilled.
    pub fn surface_velocity(&self, shape: &Shape, out: &mut Vec<Vector2<f64>>) {
        out.clear();
        out.extend(
            shape
                .outline
                .iter()
                .zip(&shape.outline_velocity)
                .map(|(p, u)| {
                    let r = self.rotate(p);
                    self.velocity + self.angular_velocity * Vector2::new(-r.y, r.x) + self.rotate(u)
                }),
        );
    }

    /// World positions of the outline points (m). `out` is cleared and refilled.
    pub fn world_outline(&self, shape: &Shape, out: &mut Vec<Vector2<f64>>) {
        out.clear();
        out.extend(shape.outline.iter().map(|p| self.to_world(p)));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{BodyConfig, Gait, GaitParams, Kinematics};
    use std::f64::consts::PI;

    fn gait_shape(kin: &Kinematics, gait: &GaitParams, t: f64) -> Shape {
        let n = kin.num_joints();
        let (mut a, mut r) = (vec![0.0; n], vec![0.0; n]);
        gait.joint_angles(t, kin.joint_positions(), &mut a, &mut r);
        kin.shape(&a, &r)
    }

    /// Swims `duration` seconds in vacuum with `steps` steps, checking the momenta every step.
    fn vacuum_run(
        kin: &Kinematics,
        gait: &GaitParams,
        duration: f64,
        steps: usize,
        start: RigidState,
    ) -> RigidState {
        let dt = duration / steps as f64;
        let mut state = start.with_shape(&gait_shape(kin, gait, 0.0));
        for k in 1..=steps {
            let shape = gait_shape(kin, gait, k as f64 * dt);
            state.advance(Vector2::zeros(), 0.0, dt, &shape);
            assert_eq!(state.velocity, Vector2::zeros());
            assert_eq!(state.angular_momentum, 0.0);
            assert_eq!(state.angular_velocity, 0.0);
            assert_eq!(state.heading_rate, -shape.frame_spin);
        }
        state
    }

    /// -integral of frame_spin over [0, duration] by Simpson's rule on 4000 intervals (error ~ h^4, far below
    /// the trapezoid steps tested against it).
    fn turn_reference(kin: &Kinematics, gait: &GaitParams, duration: f64) -> f64 {
        let m = 4000;
        let h = duration / m as f64;
        let mut integral = 0.0;
        for k in 0..=m {
            let w = if k == 0 || k == m {
                1.0
            } else if k % 2 == 1 {
                4.0
            } else {
                2.0
            };
            integral += w * gait_shape(kin, gait, k as f64 * h).frame_spin;
        }
        -integral * h / 3.0
    }

    #[test]
    fn vacuum_keeps_com_and_turns_only_through_frame_spin() {
        let kin = Kinematics::new(&BodyConfig::default()).unwrap();
        let gait = GaitParams::larva_default();
        let start = RigidState::at_rest(Vector2::new(0.01, -0.02), 0.3);
        // Part of a period: the trapezoid on heading_rate converges at second order.
        let duration = 0.37 * gait.period();
        let expected = start.heading + turn_reference(&kin, &gait, duration);
        let coarse = vacuum_run(&kin, &gait, duration, 100, start);
        let fine = vacuum_run(&kin, &gait, duration, 200, start);
        assert_eq!(coarse.position, start.position);
        assert_eq!(fine.position, start.position);
        let (e_coarse, e_fine) = (
            (coarse.heading - expected).abs(),
            (fine.heading - expected).abs(),
        );
        let turn = (expected - start.heading).abs();
        assert!(
            turn > 0.1,
            "the deformation turns the head frame by {turn} rad"
        );
        assert!(
            e_fine < 1e-3 * turn,
            "heading error {e_fine:e} of a {turn} rad turn"
        );
        let order = (e_coarse / e_fine).log2();
        assert!(
            (order - 2.0).abs() < 0.3,
            "observed order {order} ({e_coarse:e} -> {e_fine:e})"
        );
        // A whole period: the heading returns to the start plus the net (geometric) turn of one stroke.
        let period = vacuum_run(&kin, &gait, gait.period(), 400, start);
        let net = turn_reference(&kin, &gait, gait.period());
        assert!(
            (period.heading - start.heading - net).abs() < 1e-6,
            "net turn {net}"
        );
    }

    #[test]
    fn constant_force_gives_exact_parabola() {
        let kin = Kinematics::new(&BodyConfig::default()).unwrap();
        let shape = kin.straight_shape();
        let force = Vector2::new(3e-4, -1e-4);
        let mut state = RigidState::at_rest(Vector2::zeros(), 0.0).with_shape(&shape);
        let dt = 1e-3;
        for k in 1..=500 {
            state.advance(force, 0.0, dt, &shape);
            let t = k as f64 * dt;
            let expected = force * t * t / (2.0 * shape.mass);
            assert!(
                (state.position - expected).norm() < 1e-12 * expected.norm(),
                "t = {t}"
            );
            assert!(
                (state.velocity - force * t / shape.mass).norm() < 1e-12 * state.velocity.norm()
            );
        }
        assert_eq!(state.heading, 0.0);
    }

    #[test]
    fn constant_torque_on_rigid_body_gives_exact_rotation() {
        let kin = Kinematics::new(&BodyConfig::default()).unwrap();
        let shape = kin.straight_shape();
        let torque = 2e-9;
        let mut state = RigidState::at_rest(Vector2::zeros(), 1.0);
        let dt = 1e-3;
        for k in 1..=400 {
            state.advance(Vector2::zeros(), torque, dt, &shape);
            let t = k as f64 * dt;
            assert!((state.angular_momentum - torque * t).abs() < 1e-12 * torque * t);
            let turn = torque * t * t / (2.0 * shape.inertia);
            assert!(
                (state.heading - 1.0 - turn).abs() < 1e-12 * turn.max(1.0),
                "t = {t}"
            );
        }
        assert_eq!(state.position, Vector2::zeros());
    }

    #[test]
    fn world_transforms_rotate_and_translate() {
        let kin = Kinematics::new(&BodyConfig::default()).unwrap();
        let shape = kin.straight_shape();
        let mut state = RigidState::at_rest(Vector2::new(1.0, 2.0), 0.5 * PI);
        assert!((state.rotate(&Vector2::new(1.0, 0.0)) - Vector2::new(0.0, 1.0)).norm() < 1e-15);
        assert!((state.to_world(&Vector2::new(0.0, 1.0)) - Vector2::new(0.0, 2.0)).norm() < 1e-15);
        let mut world = Vec::new();
        state.world_outline(&shape, &mut world);
        // The head tip (point 0) lies ahead of the COM, i.e. along +y for heading pi/2.
        assert!(world[0].y > 2.0 && (world[0].x - 1.0).abs() < 1e-15);
        // Rigid motion of a straight body: U + Omega z x r.
        state.velocity = Vector2::new(0.1, 0.0);
        state.angular_velocity = 2.0;
        let mut v = Vec::new();
        state.surface_velocity(&shape, &mut v);
        for (p, u) in world.iter().zip(&v) {
            let r = p - state.position;
            assert!((u - (Vector2::new(0.1, 0.0) + 2.0 * Vector2::new(-r.y, r.x))).norm() < 1e-15);
        }
    }

    #[test]
    fn surface_velocity_matches_motion_of_world_outline() {
        let kin = Kinematics::new(&BodyConfig::default()).unwrap();
        let gait = GaitParams::larva_default();
        let steps = 4000;
        let dt = gait.period() / steps as f64;
        // Drift and a steady spin H on top of the deformation, so every term of U + Omega x r + R u_def counts.
        let mut state = RigidState::at_rest(Vector2::zeros(), 0.2);
        state.velocity = Vector2::new(0.02, 0.01);
        state.angular_momentum = 3.0 * gait_shape(&kin, &gait, 0.0).inertia;
        state = state.with_shape(&gait_shape(&kin, &gait, 0.0));
        let mut states = vec![state];
        for k in 1..=steps / 2 {
            state.advance(
                Vector2::zeros(),
                0.0,
                dt,
                &gait_shape(&kin, &gait, k as f64 * dt),
            );
            states.push(state);
        }
        let (mut before, mut after, mut velocity) = (Vec::new(), Vec::new(), Vec::new());
        for k in [1, 333, 1000, 1999] {
            states[k - 1].world_outline(&gait_shape(&kin, &gait, (k - 1) as f64 * dt), &mut before);
            states[k + 1].world_outline(&gait_shape(&kin, &gait, (k + 1) as f64 * dt), &mut after);
            states[k].surface_velocity(&gait_shape(&kin, &gait, k as f64 * dt), &mut velocity);
            let max = velocity.iter().map(|v| v.norm()).fold(0.0, f64::max);
            for i in 0..velocity.len() {
                let fd = (after[i] - before[i]) / (2.0 * dt);
                // Central difference O(dt^2 |x'''|) and the trapezoid heading O(dt^2): ~1e-5 of the peak speed.
                let err = (fd - velocity[i]).norm();
                assert!(err < 1e-4 * max, "step {k} point {i}: {err:e} of {max}");
            }
        }
    }

    #[test]
    fn json_round_trip() {
        let mut state = RigidState::at_rest(Vector2::new(1.5, -2.0), 0.25);
        state.velocity = Vector2::new(0.1, 0.2);
        state.angular_momentum = 1e-9;
        let text = serde_json::to_string(&state).unwrap();
        assert!(text.contains("\"position\":[1.5,-2.0]"));
        let back: RigidState = serde_json::from_str(&text).unwrap();
        assert_eq!(back, state);
    }
}
