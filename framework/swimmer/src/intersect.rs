//! Self-intersection of the body outline: a polygon test and a whole-period check of a gait, so that no
//! solver is handed a body that bends through itself.

use crate::{Gait, Kinematics, Result, Shape, SwimmerError, Vector2};

/// Twice the signed area of the triangle (a, b, c): > 0 when c lies left of a -> b.
fn orient(a: Vector2<f64>, b: Vector2<f64>, c: Vector2<f64>) -> f64 {
    (b.x - a.x) * (c.y - a.y) - (b.y - a.y) * (c.x - a.x)
}

/// Whether c, known to be collinear with a -> b, lies within the segment's bounding box.
fn within(a: Vector2<f64>, b: Vector2<f64>, c: Vector2<f64>) -> bool {
    c.x >= a.x.min(b.x) && c.x <= a.x.max(b.x) && c.y >= a.y.min(b.y) && c.y <= a.y.max(b.y)
}

/// Whether the closed segments a-b and c-d share a point (proper crossing, touching or collinear overlap).
fn segments_meet(a: Vector2<f64>, b: Vector2<f64>, c: Vector2<f64>, d: Vector2<f64>) -> bool {
    let (d1, d2) = (orient(c, d, a), orient(c, d, b));
    let (d3, d4) = (orient(a, b, c), orient(a, b, d));
    if ((d1 > 0.0 && d2 < 0.0) || (d1 < 0.0 && d2 > 0.0))
        && ((d3 > 0.0 && d4 < 0.0) || (d3 < 0.0 && d4 > 0.0))
    {
        return true;
    }
    (d1 == 0.0 && within(c, d, a))
        || (d2 == 0.0 && within(c, d, b))
        || (d3 == 0.0 && within(a, b, c))
        || (d4 == 0.0 && within(a, b, d))
}

/// First pair (i, j) of non-adjacent outline edges that cross, if any: the smallest i, then the smallest j.
///
/// Edge i joins points i and i + 1 (the last edge closes the polygon back to point 0); i < j. Edges that
/// merely touch count as crossing: a body touching itself is as unusable to a solver as one overlapping.
///
/// A sweep over x: the edges sorted by the left end of their bounding box, each compared only with the
/// edges whose x range starts before its own ends. A body's edges are short, so each meets a handful of
/// others in x, and the check costs O(n log n) instead of the n^2 / 2 box tests of every pair (which, at 64
/// shapes per gait, cost a surrogate rollout more than its 121 frames).
pub fn self_intersection(outline: &[Vector2<f64>]) -> Option<(usize, usize)> {
    let n = outline.len();
    if n < 4 {
        return None;
    }
    let edge = |i: usize| (outline[i], outline[(i + 1) % n]);
    let boxes: Vec<[f64; 4]> = (0..n)
        .map(|i| {
            let (a, b) = edge(i);
            [a.x.min(b.x), a.x.max(b.x), a.y.min(b.y), a.y.max(b.y)]
        })
        .collect();
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&i, &j| boxes[i][0].total_cmp(&boxes[j][0]));
    // Edges i and i + 1 share a point, and so do edges n - 1 and 0.
    let adjacent = |i: usize, j: usize| {
        let (lo, hi) = (i.min(j), i.max(j));
        hi - lo == 1 || (lo == 0 && hi == n - 1)
    };
    let mut first: Option<(usize, usize)> = None;
    for (k, &i) in order.iter().enumerate() {
        let bi = boxes[i];
        for &j in &order[k + 1..] {
            let bj = boxes[j];
            if bj[0] > bi[1] {
                break;
            }
            if adjacent(i, j) || bj[2] > bi[3] || bj[3] < bi[2] {
                continue;
            }
            let pair = (i.min(j), i.max(j));
            if first.is_some_and(|f| f <= pair) {
                continue;
            }
            let ((a, b), (c, d)) = (edge(pair.0), edge(pair.1));
            if segments_meet(a, b, c, d) {
                first = Some(pair);
            }
        }
    }
    first
}

/// Samples `samples` instants over one period of `gait` and returns an error naming the time (s) and the edges if
/// the outline self-intersects, or if angles are non-finite.
///
/// The instants are t_k = k T / samples, k = 0..samples, T = `gait.period()` (which must be finite and > 0).
pub fn check_gait(kin: &Kinematics, gait: &dyn Gait, samples: usize) -> Result<()> {
    if samples == 0 {
        return Err(SwimmerError::invalid(
            "samples",
            samples,
            "need at least one sample",
        ));
    }
    let period = gait.period();
    if !period.is_finite() || period <= 0.0 {
        return Err(SwimmerError::invalid(
            "period",
            period,
            "gait period must be finite and > 0 (s)",
        ));
    }
    let joints = kin.joint_positions();
    let (mut angles, mut rates) = (vec![0.0; joints.len()], vec![0.0; joints.len()]);
    let mut shape = Shape::default();
    for k in 0..samples {
        let time = period * k as f64 / samples as f64;
        gait.joint_angles(time, joints, &mut angles, &mut rates);
        for (joint, (&a, &r)) in angles.iter().zip(&rates).enumerate() {
            let bad = if !a.is_finite() {
                Some(("angle", a))
            } else if !r.is_finite() {
                Some(("rate", r))
            } else {
                None
            };
            if let Some((quantity, value)) = bad {
                return Err(SwimmerError::NonFinite {
                    time,
                    joint,
                    s: joints[joint],
                    quantity,
                    value,
                });
            }
        }
        kin.shape_into(&angles, &rates, &mut shape);
        if let Some((first, second)) = self_intersection(&shape.outline) {
            return Err(SwimmerError::SelfIntersection {
                time,
                first,
                second,
            });
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gait::LARVA_AMPLITUDE;
    use crate::{BodyConfig, GaitParams, OUTLINE_POINTS};
    use std::f64::consts::PI;

    fn polygon(n: usize, f: impl Fn(f64) -> Vector2<f64>) -> Vec<Vector2<f64>> {
        // Offset the parameter so that no vertex lands exactly on the figure-8's crossing point.
        (0..n)
            .map(|k| f(2.0 * PI * (k as f64 + 0.3) / n as f64))
            .collect()
    }

    /// Every pair of non-adjacent edges, in order: what the sweep must agree with.
    fn first_crossing_by_brute_force(outline: &[Vector2<f64>]) -> Option<(usize, usize)> {
        let n = outline.len();
        if n < 4 {
            return None;
        }
        let edge = |i: usize| (outline[i], outline[(i + 1) % n]);
        for i in 0..n {
            let last = if i == 0 { n - 1 } else { n };
            for j in i + 2..last {
                let ((a, b), (c, d)) = (edge(i), edge(j));
                if segments_meet(a, b, c, d) {
                    return Some((i, j));
                }
            }
        }
        None
    }

    /// Random star-shaped and random-walk polygons (many crossing, some not) and the larva over a period: the
    /// sweep finds the same first crossing as comparing every pair.
    #[test]
    fn the_sweep_finds_what_every_pair_finds() {
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let mut uniform = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let (mut crossing, mut simple) = (0, 0);
        for case in 0..300 {
            let n = 4 + case % 60;
            let outline: Vec<Vector2<f64>> = if case % 2 == 0 {
                (0..n)
                    .map(|k| {
                        let t = 2.0 * PI * k as f64 / n as f64;
                        let r = 0.5 + uniform();
                        Vector2::new(r * t.cos(), r * t.sin())
                    })
                    .collect()
            } else {
                let mut p = Vector2::new(0.0, 0.0);
                (0..n)
                    .map(|_| {
                        p += Vector2::new(uniform() - 0.5, uniform() - 0.5);
                        p
                    })
                    .collect()
            };
            let want = first_crossing_by_brute_force(&outline);
            assert_eq!(self_intersection(&outline), want, "case {case}");
            if want.is_some() {
                crossing += 1;
            } else {
                simple += 1;
            }
        }
        assert!(
            crossing > 50 && simple > 50,
            "{crossing} crossing, {simple} simple"
        );
        let kin = Kinematics::new(&BodyConfig::default()).unwrap();
        let gait = GaitParams {
            amplitude: [0.0, 0.0, 3.3, -2.2, 0.0, 0.0],
            ..GaitParams::larva_default()
        };
        let (mut angles, mut rates) = (vec![0.0; kin.num_joints()], vec![0.0; kin.num_joints()]);
        let mut shape = Shape::default();
        for k in 0..16 {
            gait.joint_angles(
                gait.period() * k as f64 / 16.0,
                kin.joint_positions(),
                &mut angles,
                &mut rates,
            );
            kin.shape_into(&angles, &rates, &mut shape);
            assert_eq!(
                self_intersection(&shape.outline),
                first_crossing_by_brute_force(&shape.outline)
            );
        }
    }

    #[test]
    fn circle_and_square_are_simple() {
        let circle = polygon(400, |t| Vector2::new(t.cos(), t.sin()));
        assert_eq!(self_intersection(&circle), None);
        let square = vec![
            Vector2::new(0.0, 0.0),
            Vector2::new(1.0, 0.0),
            Vector2::new(1.0, 1.0),
            Vector2::new(0.0, 1.0),
        ];
        assert_eq!(self_intersection(&square), None);
        assert_eq!(self_intersection(&square[..3]), None);
    }

    #[test]
    fn figure_eight_crosses_at_its_centre() {
        // Lemniscate of Gerono: x = sin t, y = sin t cos t crosses itself at the origin (t = 0 and t = pi).
        let n = 200;
        let eight = polygon(n, |t| Vector2::new(t.sin(), t.sin() * t.cos()));
        let (i, j) = self_intersection(&eight).expect("figure-8 crosses");
        // The crossing edges are the ones straddling t = pi and t = 2 pi: edge n/2 - 1 and edge n - 1.
        assert_eq!((i, j), (n / 2 - 1, n - 1));
        // A bow tie: edges 0 and 2 cross.
        let bow = vec![
            Vector2::new(0.0, 0.0),
            Vector2::new(1.0, 1.0),
            Vector2::new(1.0, 0.0),
            Vector2::new(0.0, 1.0),
        ];
        assert_eq!(self_intersection(&bow), Some((0, 2)));
        // Touching at a vertex counts.
        let touch = vec![
            Vector2::new(0.0, 0.0),
            Vector2::new(2.0, 0.0),
            Vector2::new(2.0, 2.0),
            Vector2::new(1.0, 0.0),
            Vector2::new(0.0, 2.0),
        ];
        assert!(self_intersection(&touch).is_some());
    }

    #[test]
    fn larva_default_passes_and_the_intersecting_amplitude_is_caught() {
        let kin = Kinematics::new(&BodyConfig::default()).unwrap();
        let gait = GaitParams::larva_default();
        assert_eq!(check_gait(&kin, &gait, 64), Ok(()));
        assert_eq!(kin.straight_shape().outline.len(), OUTLINE_POINTS);
        // c = 1.0 still clears; c = 1.05 makes the body cut through itself.
        let clears = GaitParams {
            amplitude: [0.0, 0.0, 3.0, -2.0, 0.0, 0.0],
            ..gait.clone()
        };
        assert_eq!(check_gait(&kin, &clears, 64), Ok(()));
        let c = 1.05;
        assert!(c > LARVA_AMPLITUDE);
        let bigger = GaitParams {
            amplitude: [0.0, 0.0, 3.0 * c, -2.0 * c, 0.0, 0.0],
            ..gait
        };
        assert!(matches!(
            check_gait(&kin, &bigger, 64),
            Err(SwimmerError::SelfIntersection { .. })
        ));
    }

    #[test]
    fn rejects_huge_amplitude_and_non_finite_gaits() {
        let kin = Kinematics::new(&BodyConfig::default()).unwrap();
        let huge = GaitParams {
            amplitude: [2.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            ..GaitParams::larva_default()
        };
        let err = check_gait(&kin, &huge, 64).unwrap_err();
        let SwimmerError::SelfIntersection { time, .. } = err else {
            panic!("expected a self-intersection, got {err}")
        };
        assert!((0.0..huge.period()).contains(&time));
        assert!(err.to_string().contains("edges"));
        let nan = GaitParams {
            phase: [f64::NAN, 0.0, 0.0, 0.0, 0.0],
            ..GaitParams::larva_default()
        };
        let err = check_gait(&kin, &nan, 8).unwrap_err();
        assert!(
            matches!(
                err,
                SwimmerError::NonFinite {
                    joint: 0,
                    quantity: "angle",
                    ..
                }
            ),
            "{err}"
        );
        assert!(check_gait(&kin, &GaitParams::larva_default(), 0).is_err());
    }
}
