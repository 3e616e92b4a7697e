//! Turns joint angles into the body shape: midline, material outline points, their zero-momentum deformation
//! velocities, and the mass and moment of inertia of the body, all in the head-aligned, COM-centred shape
//! frame.
//!
//! Construction (as in the project physics notes on free swimming with prescribed deformation): N rigid segments of length
//! l = L/N; segment headings psi_0 = 0, psi_i = psi_{i-1} + theta_i; nodes r_0 = 0 (head tip),
//! r_{i+1} = r_i - l (cos psi_i, sin psi_i), so the body extends toward -x from the head. Rates follow
//! analytically. Normals come from a blended tangent angle psi~(s), linear between segment centres, so the
//! outline has no kinks at the joints; the slice at s spans r(s) +- h(s) n(psi~(s)) with h = w(s) L / 2.
//! Mass sits on the midline slices; the semicircular end caps only close the outline.

use crate::body::MAX_SEGMENTS;
use crate::{BodyConfig, OUTLINE_POINTS, Result, Vector2};
use std::f64::consts::PI;

/// Minimum number of mass slices along the midline. The count is rounded up to an even number per segment
/// so that no slice straddles a joint and the segment centres, where psi~ has kinks, fall on slice
/// boundaries: the midpoint sums are then exact for the polynomial integrands of a uniform-width body.
const MIN_MASS_SLICES: usize = 256;

/// Intervals of the arc-length table that places outline points uniformly along the straight body's sides.
const ARC_TABLE_INTERVALS: usize = 4096;

/// Linear interpolation of the segment headings: psi~ = (1 - u) psi_lo + u psi_hi.
#[derive(Clone, Copy, Debug)]
struct Blend {
    lo: usize,
    hi: usize,
    u: f64,
}

/// A material point of the midline: on segment `seg`, `offset` metres from node `seg` toward the tail.
#[derive(Clone, Copy, Debug)]
struct Anchor {
    seg: usize,
    offset: f64,
    blend: Blend,
}

/// A material outline point: at distance `radius` (m) from its midline anchor, in the direction at `angle`
/// (rad) from the blended tangent (+pi/2: left side, -pi/2: right side, other angles: end caps).
#[derive(Clone, Copy, Debug)]
struct OutlinePoint {
    anchor: Anchor,
    radius: f64,
    angle: f64,
}

/// A midline slice: point mass at its anchor plus its own moment of inertia, spinning with psi~.
#[derive(Clone, Copy, Debug)]
struct MassSlice {
    anchor: Anchor,
    /// kg per unit depth.
    mass: f64,
    /// Moment of inertia about the slice centre (kg m^2 per unit depth).
    spin_inertia: f64,
}

/// Precomputed body (mass samples along the midline, material outline points) that turns joint angles into
/// shapes.
#[derive(Clone, Debug)]
pub struct Kinematics {
    body: BodyConfig,
    joints: Vec<f64>,
    segment_length: f64,
    slices: Vec<MassSlice>,
    outline: Vec<OutlinePoint>,
    mass: f64,
}

/// The body shape at one instant in its shape frame: COM at the origin, x axis along the head segment
/// pointing from the neck to the head tip (so the world heading of the swimmer is the rotation of this
/// frame).
#[derive(Clone, Debug, Default)]
pub struct Shape {
    /// Midline nodes, segments + 1 of them, head tip first (m).
    pub midline: Vec<Vector2<f64>>,
    /// Exactly [`OUTLINE_POINTS`] material points, closed polygon (the last joins the first), counter-clockwise
    /// (m). Point 0 is the head tip; the points are uniform in arc length on the straight body and keep their
    /// material identity as it bends.
    pub outline: Vec<Vector2<f64>>,
    /// Deformation velocity of each outline point in the shape frame with zero net linear and zero net angular
    /// momentum (m/s).
    pub outline_velocity: Vec<Vector2<f64>>,
    /// Body mass (kg per unit depth).
    pub mass: f64,
    /// Moment of inertia about the COM (kg m^2 per unit depth).
    pub inertia: f64,
    /// L_q / I: angular momentum of the raw deformation (the motion relative to the head-aligned frame) about
    /// the COM divided by I (rad/s); the shape frame turns at heading_rate = Omega - frame_spin.
    pub frame_spin: f64,
}

/// Midline state of one instant in the construction frame (head tip at the origin, head segment along +x).
struct Pose {
    nodes: [Vector2<f64>; MAX_SEGMENTS + 1],
    node_velocity: [Vector2<f64>; MAX_SEGMENTS + 1],
    /// (cos psi_i, sin psi_i): unit vector from the tail end of segment i toward its head end.
    tangent: [Vector2<f64>; MAX_SEGMENTS],
    psi: [f64; MAX_SEGMENTS],
    psi_rate: [f64; MAX_SEGMENTS],
}

/// z x v for the unit vector z out of the plane.
fn perp(v: Vector2<f64>) -> Vector2<f64> {
    Vector2::new(-v.y, v.x)
}

/// z-component of a x b.
fn cross(a: Vector2<f64>, b: Vector2<f64>) -> f64 {
    a.x * b.y - a.y * b.x
}

impl Pose {
    fn new(segments: usize, l: f64, angles: &[f64], rates: &[f64]) -> Self {
        let mut pose = Self {
            nodes: [Vector2::zeros(); MAX_SEGMENTS + 1],
            node_velocity: [Vector2::zeros(); MAX_SEGMENTS + 1],
            tangent: [Vector2::zeros(); MAX_SEGMENTS],
            psi: [0.0; MAX_SEGMENTS],
            psi_rate: [0.0; MAX_SEGMENTS],
        };
        for i in 0..segments {
            if i > 0 {
                pose.psi[i] = pose.psi[i - 1] + angles[i - 1];
                pose.psi_rate[i] = pose.psi_rate[i - 1] + rates[i - 1];
            }
            let (sin, cos) = pose.psi[i].sin_cos();
            let t = Vector2::new(cos, sin);
            pose.tangent[i] = t;
            pose.nodes[i + 1] = pose.nodes[i] - l * t;
            pose.node_velocity[i + 1] = pose.node_velocity[i] - l * pose.psi_rate[i] * perp(t);
        }
        pose
    }

    /// Position and velocity of a midline material point.
    fn midline(&self, a: &Anchor) -> (Vector2<f64>, Vector2<f64>) {
        let t = self.tangent[a.seg];
        let q = self.nodes[a.seg] - a.offset * t;
        let q_dot = self.node_velocity[a.seg] - a.offset * self.psi_rate[a.seg] * perp(t);
        (q, q_dot)
    }

    /// Blended tangent angle psi~ (rad) and its rate (rad/s).
    fn blended(&self, b: &Blend) -> (f64, f64) {
        let psi = (1.0 - b.u) * self.psi[b.lo] + b.u * self.psi[b.hi];
        let rate = (1.0 - b.u) * self.psi_rate[b.lo] + b.u * self.psi_rate[b.hi];
        (psi, rate)
    }

    /// Position and velocity of a material outline point.
    fn outline(&self, p: &OutlinePoint) -> (Vector2<f64>, Vector2<f64>) {
        let (q, q_dot) = self.midline(&p.anchor);
        let (psi, psi_rate) = self.blended(&p.anchor.blend);
        let (sin, cos) = (psi + p.angle).sin_cos();
        let e = Vector2::new(cos, sin);
        (q + p.radius * e, q_dot + p.radius * psi_rate * perp(e))
    }
}

/// Mass moments of one instant, in the construction frame.
#[derive(Clone, Copy, Debug)]
struct Moments {
    com: Vector2<f64>,
    com_velocity: Vector2<f64>,
    inertia: f64,
    frame_spin: f64,
}

impl Kinematics {
    /// Precomputes the mass slices and the material outline points of `body` (validated first).
    pub fn new(body: &BodyConfig) -> Result<Self> {
        body.validate()?;
        let n = body.segments;
        let length = body.length;
        let l = body.segment_length();
        let half_width = |s: f64| 0.5 * body.width.width(s) * length;

        let per_segment = MIN_MASS_SLICES.div_ceil(n).next_multiple_of(2);
        let count = per_segment * n;
        let ds = 1.0 / count as f64;
        let slices: Vec<MassSlice> = (0..count)
            .map(|k| {
                let s = (k as f64 + 0.5) * ds;
                let w = body.width.width(s) * length;
                let mass = body.density * w * length * ds;
                // The slice is a w x (L ds) rectangle; keeping its along-body extent makes the sum exact for a
                // straight uniform body.
                let spin_inertia = mass * (w * w + (length * ds).powi(2)) / 12.0;
                MassSlice {
                    anchor: anchor(n, l, s),
                    mass,
                    spin_inertia,
                }
            })
            .collect();
        let mass = slices.iter().map(|m| m.mass).sum();

        // Arc length along one side of the straight body, (-s L, h(s)): integral of sqrt(L^2 + h'(s)^2) ds
        // tabulated with 3-point Gauss-Legendre per interval, so the points are uniform in true arc length.
        let speed = |s: f64| length.hypot(0.5 * length * body.width.slope(s));
        let (node, weight) = ((0.6f64).sqrt() * 0.5, [5.0 / 18.0, 8.0 / 18.0, 5.0 / 18.0]);
        let gauss = |a: f64, b: f64| {
            let (mid, span) = (0.5 * (a + b), b - a);
            let points = [mid - node * span, mid, mid + node * span];
            points
                .iter()
                .zip(weight)
                .map(|(&s, w)| w * speed(s))
                .sum::<f64>()
                * span
        };
        let ds_table = 1.0 / ARC_TABLE_INTERVALS as f64;
        let mut cumulative = Vec::with_capacity(ARC_TABLE_INTERVALS + 1);
        cumulative.push(0.0);
        for j in 1..=ARC_TABLE_INTERVALS {
            let piece = gauss((j - 1) as f64 * ds_table, j as f64 * ds_table);
            cumulative.push(cumulative[j - 1] + piece);
        }
        let side = cumulative[ARC_TABLE_INTERVALS];
        // s at arc length a along the side: linear in the table, then Newton on the arc-length integral,
        // because linear interpolation alone leaves ~1e-5 of the spacing where the width bends sharply.
        let side_s = |a: f64| {
            let j = cumulative
                .partition_point(|&c| c <= a)
                .clamp(1, ARC_TABLE_INTERVALS)
                - 1;
            let frac = ((a - cumulative[j]) / (cumulative[j + 1] - cumulative[j])).clamp(0.0, 1.0);
            let s_j = j as f64 * ds_table;
            let mut s = s_j + frac * ds_table;
            for _ in 0..2 {
                s -= (cumulative[j] + gauss(s_j, s) - a) / speed(s);
            }
            s.clamp(0.0, 1.0)
        };
        let (h0, h1) = (half_width(0.0), half_width(1.0));
        let head_quarter = 0.5 * PI * h0;
        let tail_cap = PI * h1;
        let perimeter = 2.0 * head_quarter + 2.0 * side + tail_cap;
        let head = anchor(n, l, 0.0);
        let tail = anchor(n, l, 1.0);
        let outline = (0..OUTLINE_POINTS)
            .map(|k| {
                // Walk counter-clockwise from the head tip: head cap to the left side, left side to the tail,
                // tail cap, right side back to the head, head cap to the tip.
                let mut a = perimeter * k as f64 / OUTLINE_POINTS as f64;
                if a < head_quarter {
                    return OutlinePoint {
                        anchor: head,
                        radius: h0,
                        angle: a / h0,
                    };
                }
                a -= head_quarter;
                if a < side {
                    let s = side_s(a);
                    return OutlinePoint {
                        anchor: anchor(n, l, s),
                        radius: half_width(s),
                        angle: 0.5 * PI,
                    };
                }
                a -= side;
                if a < tail_cap {
                    return OutlinePoint {
                        anchor: tail,
                        radius: h1,
                        angle: 0.5 * PI + a / h1,
                    };
                }
                a -= tail_cap;
                if a < side {
                    let s = side_s(side - a);
                    return OutlinePoint {
                        anchor: anchor(n, l, s),
                        radius: half_width(s),
                        angle: -0.5 * PI,
                    };
                }
                a -= side;
                OutlinePoint {
                    anchor: head,
                    radius: h0,
                    angle: -0.5 * PI + a / h0,
                }
            })
            .collect();

        Ok(Self {
            body: body.clone(),
            joints: body.joint_positions(),
            segment_length: l,
            slices,
            outline,
            mass,
        })
    }

    /// The body this kinematics was built for.
    pub fn body(&self) -> &BodyConfig {
        &self.body
    }

    /// Normalised arc-length positions of the joints, head to tail (the order of the angle slices).
    pub fn joint_positions(&self) -> &[f64] {
        &self.joints
    }

    /// Number of joints, segments - 1.
    pub fn num_joints(&self) -> usize {
        self.joints.len()
    }

    /// Body mass (kg per unit depth); the same for every shape.
    pub fn mass(&self) -> f64 {
        self.mass
    }

    /// The shape for joint angles (rad) and their rates (rad/s), head to tail. Panics if either slice does not
    /// have [`Kinematics::num_joints`] entries.
    pub fn shape(&self, angles: &[f64], rates: &[f64]) -> Shape {
        let mut out = Shape::default();
        self.shape_into(angles, rates, &mut out);
        out
    }

    /// As [`Kinematics::shape`], writing into `out`; no allocation after the first call with the same `out`.
    pub fn shape_into(&self, angles: &[f64], rates: &[f64], out: &mut Shape) {
        let pose = self.pose(angles, rates);
        let m = self.moments(&pose);
        out.midline.clear();
        out.midline
            .extend(pose.nodes[..=self.body.segments].iter().map(|r| r - m.com));
        out.outline.clear();
        out.outline_velocity.clear();
        for p in &self.outline {
            let (r, r_dot) = pose.outline(p);
            let rel = r - m.com;
            out.outline.push(rel);
            out.outline_velocity
                .push(r_dot - m.com_velocity - m.frame_spin * perp(rel));
        }
        out.mass = self.mass;
        out.inertia = m.inertia;
        out.frame_spin = m.frame_spin;
    }

    /// The straight body at rest (all joint angles and rates zero).
    pub fn straight_shape(&self) -> Shape {
        let zeros = vec![0.0; self.num_joints()];
        self.shape(&zeros, &zeros)
    }

    fn pose(&self, angles: &[f64], rates: &[f64]) -> Pose {
        let joints = self.num_joints();
        assert_eq!(
            angles.len(),
            joints,
            "angles must have one entry per joint ({joints})"
        );
        assert_eq!(
            rates.len(),
            joints,
            "rates must have one entry per joint ({joints})"
        );
        Pose::new(self.body.segments, self.segment_length, angles, rates)
    }

    /// COM, COM velocity, I and L_q / I. Two passes, so the second-moment sums are taken about the COM
    /// instead of cancelling large head-tip moments.
    fn moments(&self, pose: &Pose) -> Moments {
        let mut first = Vector2::zeros();
        let mut first_rate = Vector2::zeros();
        for slice in &self.slices {
            let (q, q_dot) = pose.midline(&slice.anchor);
            first += slice.mass * q;
            first_rate += slice.mass * q_dot;
        }
        let com = first / self.mass;
        let com_velocity = first_rate / self.mass;
        let mut inertia = 0.0;
        let mut momentum = 0.0;
        for slice in &self.slices {
            let (q, q_dot) = pose.midline(&slice.anchor);
            let (rel, rel_dot) = (q - com, q_dot - com_velocity);
            let (_, spin) = pose.blended(&slice.anchor.blend);
            inertia += slice.mass * rel.norm_squared() + slice.spin_inertia;
            momentum += slice.mass * cross(rel, rel_dot) + slice.spin_inertia * spin;
        }
        Moments {
            com,
            com_velocity,
            inertia,
            frame_spin: momentum / inertia,
        }
    }
}

/// The midline material point at normalised arc length s of a body with n segments of length l (m).
fn anchor(n: usize, l: f64, s: f64) -> Anchor {
    let x = s * n as f64;
    let seg = (x.floor() as usize).min(n - 1);
    let offset = (x - seg as f64) * l;
    // Segment centres sit at x = i + 0.5; psi~ is constant outside the first and last centre.
    let c = x - 0.5;
    let blend = if c <= 0.0 {
        Blend {
            lo: 0,
            hi: 0,
            u: 0.0,
        }
    } else if c >= (n - 1) as f64 {
        Blend {
            lo: n - 1,
            hi: n - 1,
            u: 0.0,
        }
    } else {
        let lo = c.floor() as usize;
        Blend {
            lo,
            hi: lo + 1,
            u: c - lo as f64,
        }
    };
    Anchor { seg, offset, blend }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Gait, GaitParams, WidthProfile};

    fn uniform_body(segments: usize, width: f64) -> BodyConfig {
        BodyConfig {
            segments,
            width: WidthProfile {
                knots: vec![[0.0, width], [1.0, width]],
            },
            ..Default::default()
        }
    }

    fn perimeter(outline: &[Vector2<f64>]) -> f64 {
        (0..outline.len())
            .map(|i| (outline[(i + 1) % outline.len()] - outline[i]).norm())
            .sum()
    }

    fn signed_area(outline: &[Vector2<f64>]) -> f64 {
        0.5 * (0..outline.len())
            .map(|i| cross(outline[i], outline[(i + 1) % outline.len()]))
            .sum::<f64>()
    }

    fn gait_shape(kin: &Kinematics, gait: &GaitParams, t: f64) -> Shape {
        let n = kin.num_joints();
        let (mut a, mut r) = (vec![0.0; n], vec![0.0; n]);
        gait.joint_angles(t, kin.joint_positions(), &mut a, &mut r);
        kin.shape(&a, &r)
    }

    #[test]
    fn straight_uniform_body_matches_rectangle_and_stadium() {
        let (w, body) = (0.1, uniform_body(12, 0.1));
        let (length, rho) = (body.length, body.density);
        let kin = Kinematics::new(&body).unwrap();
        let shape = kin.straight_shape();
        assert_eq!(shape.outline.len(), OUTLINE_POINTS);
        assert_eq!(shape.outline_velocity.len(), OUTLINE_POINTS);
        assert_eq!(shape.midline.len(), 13);
        // COM at L/2 from the head: the head tip sits at +L/2, the tail tip at -L/2 on the x axis.
        assert!((shape.midline[0] - Vector2::new(length / 2.0, 0.0)).norm() < 1e-15);
        assert!((shape.midline[12] - Vector2::new(-length / 2.0, 0.0)).norm() < 1e-15);
        let mass = rho * w * length * length;
        assert!((shape.mass - mass).abs() < 1e-12 * mass);
        // Rectangle m (L^2 + (wL)^2) / 12; the brief asks for 1 %, the midpoint sums are exact to rounding.
        let rect = mass * (length * length + (w * length).powi(2)) / 12.0;
        assert!(
            (shape.inertia - rect).abs() < 1e-12 * rect,
            "I = {} vs {}",
            shape.inertia,
            rect
        );
        assert_eq!(shape.frame_spin, 0.0);
        assert!(shape.outline_velocity.iter().all(|u| u.norm() == 0.0));
        // Stadium: two sides of length L and two semicircles of radius wL/2. The inscribed polygon loses
        // (d alpha)^2 / 24 of each cap's length, d alpha = spacing / radius ~ 0.12: < 1e-4 of the perimeter.
        let exact = 2.0 * length + PI * w * length;
        let p = perimeter(&shape.outline);
        assert!(
            p < exact && (exact - p) < 1e-4 * exact,
            "perimeter {p} vs {exact}"
        );
        let area = w * length * length + PI * (w * length / 2.0).powi(2);
        let a = signed_area(&shape.outline);
        assert!(a > 0.0, "counter-clockwise");
        assert!((a - area).abs() < 1e-3 * area, "area {a} vs {area}");
    }

    #[test]
    fn default_outline_perimeter_and_uniform_spacing() {
        let body = BodyConfig::default();
        let kin = Kinematics::new(&body).unwrap();
        let shape = kin.straight_shape();
        let length = body.length;
        // Independent reference: Simpson's rule on sqrt(L^2 + h'(s)^2), h'(s) = L w'(s) / 2, per knot interval
        // (the integrand is smooth inside each), plus the two caps.
        let mut side = 0.0;
        for pair in body.width.knots.windows(2) {
            let (a, b) = (pair[0][0], pair[1][0]);
            let m = 2000;
            let h = (b - a) / m as f64;
            let f = |s: f64| length.hypot(0.5 * length * body.width.slope(s));
            let mut sum = f(a) + f(b);
            for k in 1..m {
                sum += if k % 2 == 1 { 4.0 } else { 2.0 } * f(a + k as f64 * h);
            }
            side += sum * h / 3.0;
        }
        let caps = PI * 0.5 * length * (body.width.width(0.0) + body.width.width(1.0));
        let exact = 2.0 * side + caps;
        // The polygon is inscribed: a chord spanning a turn of phi is shorter than its arc by phi^2 / 24 of it.
        // Its raw perimeter is short by ~6e-4 (sharp bends at the neck); adding the chord correction, with phi
        // the mean of the turning angles at the chord's two ends, leaves an O(spacing^4) error.
        let p = perimeter(&shape.outline);
        assert!(
            p < exact && exact - p < 1e-3 * exact,
            "perimeter {p} vs {exact}"
        );
        let n = OUTLINE_POINTS;
        let turn = |i: usize| {
            let (a, b, c) = (
                shape.outline[(i + n - 1) % n],
                shape.outline[i],
                shape.outline[(i + 1) % n],
            );
            cross(b - a, c - b).atan2((b - a).dot(&(c - b)))
        };
        let corrected: f64 = (0..n)
            .map(|i| {
                let phi = 0.5 * (turn(i) + turn((i + 1) % n));
                (shape.outline[(i + 1) % n] - shape.outline[i]).norm() * (1.0 + phi * phi / 24.0)
            })
            .sum();
        assert!(
            (corrected - exact).abs() < 2e-5 * exact,
            "corrected perimeter {corrected} vs {exact}"
        );
        // Uniform in arc length: every chord is the arc spacing, shortened only by curvature (the steepest
        // cosine blends and the caps), by well under 2 %.
        let spacing = exact / OUTLINE_POINTS as f64;
        for i in 0..OUTLINE_POINTS {
            let chord = (shape.outline[(i + 1) % OUTLINE_POINTS] - shape.outline[i]).norm();
            assert!(
                chord <= spacing * (1.0 + 1e-9) && chord > 0.98 * spacing,
                "chord {i}: {chord} vs {spacing}"
            );
        }
        // Point 0 is the head tip, ahead of the head node by the cap radius.
        let tip = shape.midline[0] + Vector2::new(0.5 * length * body.width.width(0.0), 0.0);
        assert!((shape.outline[0] - tip).norm() < 1e-15);
        assert!(signed_area(&shape.outline) > 0.0);
    }

    #[test]
    fn two_segment_body_matches_rigid_rod_formulas() {
        // Two uniform rods of mass m, length l, width wL, joined at angle theta opening at rate theta_dot, seen
        // from the frame of the first: I = m (l^2 + (wL)^2) / 6 + m l^2 (1 + cos theta) / 4 and
        // L_q = m l^2 theta_dot (1 + cos theta) / 8 + m (l^2 + (wL)^2) theta_dot / 12 (orbit + spin of rod 2).
        let (w, theta, theta_dot) = (0.08, 0.7, 3.0);
        let body = uniform_body(2, w);
        let kin = Kinematics::new(&body).unwrap();
        let shape = kin.shape(&[theta], &[theta_dot]);
        let (l, wl) = (body.length / 2.0, w * body.length);
        let m = body.density * wl * l;
        let inertia = m * (l * l + wl * wl) / 6.0 + m * l * l * (1.0 + theta.cos()) / 4.0;
        let momentum = m * l * l * theta_dot * (1.0 + theta.cos()) / 8.0
            + m * (l * l + wl * wl) * theta_dot / 12.0;
        assert!((shape.mass - 2.0 * m).abs() < 1e-12 * m);
        assert!((shape.inertia - inertia).abs() < 1e-12 * inertia);
        assert!((shape.frame_spin - momentum / inertia).abs() < 1e-12 * theta_dot);
        // COM midway between the rod centres.
        let c1 = Vector2::new(-l / 2.0, 0.0);
        let c2 = Vector2::new(-l, 0.0) - l / 2.0 * Vector2::new(theta.cos(), theta.sin());
        let head = Vector2::zeros() - (c1 + c2) / 2.0;
        assert!((shape.midline[0] - head).norm() < 1e-15);
    }

    #[test]
    fn midline_is_rigid_segments_with_head_along_x() {
        let kin = Kinematics::new(&BodyConfig::default()).unwrap();
        let gait = GaitParams::larva_default();
        let l = kin.body().segment_length();
        for &t in &[0.0, 0.031, 0.117] {
            let shape = gait_shape(&kin, &gait, t);
            for i in 0..12 {
                assert!(((shape.midline[i] - shape.midline[i + 1]).norm() - l).abs() < 1e-15);
            }
            let head = shape.midline[0] - shape.midline[1];
            assert!(head.y.abs() < 1e-18 && head.x > 0.0);
        }
    }

    /// Momentum of the deformation over the mass slices, relative to the scale of the raw motion.
    fn deformation_momentum(kin: &Kinematics, angles: &[f64], rates: &[f64]) -> (f64, f64) {
        let pose = kin.pose(angles, rates);
        let m = kin.moments(&pose);
        let (mut linear, mut linear_scale) = (Vector2::zeros(), 0.0);
        let (mut angular, mut angular_scale) = (0.0, 0.0);
        for slice in &kin.slices {
            let (q, q_dot) = pose.midline(&slice.anchor);
            let rel = q - m.com;
            let u = q_dot - m.com_velocity - m.frame_spin * perp(rel);
            let (_, spin) = pose.blended(&slice.anchor.blend);
            linear += slice.mass * u;
            linear_scale += slice.mass * q_dot.norm();
            angular += slice.mass * cross(rel, u) + slice.spin_inertia * (spin - m.frame_spin);
            angular_scale +=
                slice.mass * rel.norm() * q_dot.norm() + slice.spin_inertia * spin.abs();
        }
        (linear.norm() / linear_scale, angular.abs() / angular_scale)
    }

    #[test]
    fn deformation_carries_no_momentum() {
        let kin = Kinematics::new(&BodyConfig::default()).unwrap();
        let gait = GaitParams::larva_default();
        let n = kin.num_joints();
        let (mut a, mut r) = (vec![0.0; n], vec![0.0; n]);
        let mut spins = Vec::new();
        for k in 0..7 {
            let t = gait.period() * k as f64 / 7.0;
            gait.joint_angles(t, kin.joint_positions(), &mut a, &mut r);
            let (linear, angular) = deformation_momentum(&kin, &a, &r);
            assert!(
                linear < 1e-10 && angular < 1e-10,
                "t = {t}: linear {linear:e}, angular {angular:e}"
            );
            spins.push(kin.shape(&a, &r).frame_spin);
        }
        // The raw deformation does turn the head frame: the frame spin is not trivially zero.
        assert!(spins.iter().any(|s| s.abs() > 1.0), "{spins:?}");
    }

    #[test]
    fn outline_velocity_matches_finite_difference() {
        let kin = Kinematics::new(&BodyConfig::default()).unwrap();
        let gait = GaitParams::larva_default();
        let h = 1e-6;
        for &t in &[0.0, 0.043, 0.1, 0.171] {
            let shape = gait_shape(&kin, &gait, t);
            let (plus, minus) = (
                gait_shape(&kin, &gait, t + h),
                gait_shape(&kin, &gait, t - h),
            );
            let max_speed = shape
                .outline_velocity
                .iter()
                .map(|u| u.norm())
                .fold(0.0, f64::max);
            assert!(max_speed > 0.01, "the tail moves at order L omega");
            // Central difference of shape-frame positions (COM motion already removed), then the frame spin;
            // truncation h^2 |p'''| / 6 ~ 1e-12 * L omega^3 and rounding 1e-16 L / h ~ 1e-12 m/s: 1e-7 of the
            // peak speed is a wide margin.
            for i in 0..OUTLINE_POINTS {
                let fd = (plus.outline[i] - minus.outline[i]) / (2.0 * h)
                    - shape.frame_spin * perp(shape.outline[i]);
                let err = (fd - shape.outline_velocity[i]).norm();
                assert!(
                    err < 1e-7 * max_speed,
                    "t = {t}, point {i}: error {err:e} of {max_speed}"
                );
            }
            // The mass slices' analytic velocities agree too: dI/dt = 2 sum m (q - c).(q_dot - c_dot).
            let n = kin.num_joints();
            let (mut a, mut r) = (vec![0.0; n], vec![0.0; n]);
            gait.joint_angles(t, kin.joint_positions(), &mut a, &mut r);
            let pose = kin.pose(&a, &r);
            let m = kin.moments(&pose);
            let rate: f64 = kin
                .slices
                .iter()
                .map(|sl| {
                    let (q, q_dot) = pose.midline(&sl.anchor);
                    2.0 * sl.mass * (q - m.com).dot(&(q_dot - m.com_velocity))
                })
                .sum();
            let fd = (plus.inertia - minus.inertia) / (2.0 * h);
            assert!(
                (fd - rate).abs() < 1e-7 * shape.inertia * gait.omega,
                "dI/dt {fd:e} vs {rate:e}"
            );
        }
    }

    #[test]
    fn negated_amplitudes_mirror_the_shape() {
        let kin = Kinematics::new(&BodyConfig::default()).unwrap();
        let gait = GaitParams::larva_default();
        let mut mirror = gait.clone();
        mirror.amplitude.iter_mut().for_each(|a| *a = -*a);
        let flip = |v: Vector2<f64>| Vector2::new(v.x, -v.y);
        let length = kin.body().length;
        for &t in &[0.0, 0.05, 0.137] {
            let (a, b) = (gait_shape(&kin, &gait, t), gait_shape(&kin, &mirror, t));
            assert!((a.inertia - b.inertia).abs() < 1e-14 * a.inertia);
            assert!((a.frame_spin + b.frame_spin).abs() < 1e-12 * a.frame_spin.abs().max(1.0));
            for (p, q) in a.midline.iter().zip(&b.midline) {
                assert!((flip(*p) - q).norm() < 1e-15 * length);
            }
            // Mirroring reverses the direction of travel around the outline: point k maps to point -k.
            let speed = a
                .outline_velocity
                .iter()
                .map(|u| u.norm())
                .fold(0.0, f64::max);
            for k in 0..OUTLINE_POINTS {
                let j = (OUTLINE_POINTS - k) % OUTLINE_POINTS;
                assert!(
                    (flip(a.outline[k]) - b.outline[j]).norm() < 1e-12 * length,
                    "point {k}"
                );
                assert!(
                    (flip(a.outline_velocity[k]) - b.outline_velocity[j]).norm() < 1e-10 * speed
                );
            }
        }
    }

    #[test]
    fn shape_into_reuses_buffers() {
        let kin = Kinematics::new(&BodyConfig::default()).unwrap();
        let gait = GaitParams::larva_default();
        let n = kin.num_joints();
        let (mut a, mut r) = (vec![0.0; n], vec![0.0; n]);
        let mut out = Shape::default();
        kin.shape_into(&a, &r, &mut out);
        let ptrs = (
            out.midline.as_ptr(),
            out.outline.as_ptr(),
            out.outline_velocity.as_ptr(),
        );
        for k in 0..5 {
            gait.joint_angles(0.01 * k as f64, kin.joint_positions(), &mut a, &mut r);
            kin.shape_into(&a, &r, &mut out);
            assert_eq!(
                ptrs,
                (
                    out.midline.as_ptr(),
                    out.outline.as_ptr(),
                    out.outline_velocity.as_ptr()
                )
            );
        }
        let fresh = kin.shape(&a, &r);
        assert_eq!(fresh.outline, out.outline);
        assert_eq!(fresh.inertia, out.inertia);
    }

    #[test]
    fn rejects_invalid_body_and_wrong_lengths() {
        let bad = BodyConfig {
            segments: 0,
            ..Default::default()
        };
        assert!(
            Kinematics::new(&bad)
                .unwrap_err()
                .to_string()
                .contains("segments")
        );
        let kin = Kinematics::new(&BodyConfig::default()).unwrap();
        assert_eq!(kin.num_joints(), 11);
        assert_eq!(kin.joint_positions().len(), 11);
        let result = std::panic::catch_unwind(|| kin.shape(&[0.0; 3], &[0.0; 3]));
        assert!(result.is_err());
    }
}
