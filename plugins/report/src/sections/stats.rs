//! Statistics shared by the sections: medians, ranges and the median band of step functions.

/// The median of `values` (NaN for none).
pub(super) fn median(values: &[f64]) -> f64 {
    let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// `median [min, max]` of `values`, formatted by `f`.
pub(super) fn spread(values: &[f64], f: impl Fn(f64) -> String) -> String {
    let finite: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    if finite.is_empty() {
        return "-".into();
    }
    let lo = finite.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = finite.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    format!("{} [{}, {}]", f(median(&finite)), f(lo), f(hi))
}

pub(super) fn percent(v: f64) -> String {
    format!("{v:+.1}%")
}

/// The value at `x` of a step function given by its (sorted) jump points; `before` left of the first.
fn step_value(points: &[(f64, f64)], x: f64, before: f64) -> f64 {
    points
        .iter()
        .take_while(|p| p.0 <= x)
        .last()
        .map_or(before, |p| p.1)
}

/// Median and range over runs of step functions, sampled at every x where one of them jumps.
pub(super) fn median_band(traces: &[&Vec<(f64, f64)>], offset: f64) -> [Vec<(f64, f64)>; 3] {
    let mut xs: Vec<f64> = traces.iter().flat_map(|t| t.iter().map(|p| p.0)).collect();
    xs.sort_by(f64::total_cmp);
    xs.dedup();
    let mut out = [Vec::new(), Vec::new(), Vec::new()];
    for x in xs {
        let values: Vec<f64> = traces.iter().map(|t| step_value(t, x, 0.0)).collect();
        let lo = values.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        out[0].push((x + offset, median(&values)));
        out[1].push((x + offset, lo));
        out[2].push((x + offset, hi));
    }
    out
}
