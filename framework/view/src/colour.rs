//! Colours: one per rollout, and the diverging map for signed fields.

/// A distinct colour for the `index`-th rollout (Tableau 10, repeating).
pub fn rollout_colour(index: usize) -> rerun::Color {
    const PALETTE: [[u8; 3]; 10] = [
        [31, 119, 180],
        [255, 127, 14],
        [44, 160, 44],
        [214, 39, 40],
        [148, 103, 189],
        [140, 86, 75],
        [227, 119, 194],
        [127, 127, 127],
        [188, 189, 34],
        [23, 190, 207],
    ];
    let [r, g, b] = PALETTE[index % PALETTE.len()];
    rerun::Color::from_rgb(r, g, b)
}

/// Blue (-1) through white (0) to red (+1), clamped outside [-1, 1]; NaN is grey.
///
/// Linear in each half between the end colours of ColorBrewer's RdBu, so equal magnitudes of opposite sign
/// get equally strong colours.
pub fn diverging_rgb(value: f64) -> [u8; 3] {
    const NEGATIVE: [f64; 3] = [33.0, 102.0, 172.0];
    const POSITIVE: [f64; 3] = [178.0, 24.0, 43.0];
    const ZERO: [f64; 3] = [247.0, 247.0, 247.0];
    if value.is_nan() {
        return [128, 128, 128];
    }
    let t = value.clamp(-1.0, 1.0);
    let end = if t < 0.0 { NEGATIVE } else { POSITIVE };
    let w = t.abs();
    let mix = |k: usize| (ZERO[k] + w * (end[k] - ZERO[k])).round() as u8;
    [mix(0), mix(1), mix(2)]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn diverging_map_is_white_at_zero_and_symmetric_in_strength() {
        assert_eq!(diverging_rgb(0.0), [247, 247, 247]);
        assert_eq!(diverging_rgb(-1.0), [33, 102, 172]);
        assert_eq!(diverging_rgb(5.0), [178, 24, 43]);
        assert_eq!(diverging_rgb(f64::NAN), [128, 128, 128]);
        // Equal distance from white for +-0.5.
        let distance = |c: [u8; 3]| {
            c.iter()
                .zip([247u8; 3])
                .map(|(a, b)| (f64::from(*a) - f64::from(b)).powi(2))
                .sum::<f64>()
                .sqrt()
        };
        let (neg, pos) = (distance(diverging_rgb(-0.5)), distance(diverging_rgb(0.5)));
        let (neg_full, pos_full) = (distance(diverging_rgb(-1.0)), distance(diverging_rgb(1.0)));
        assert!((neg / neg_full - 0.5).abs() < 0.01 && (pos / pos_full - 0.5).abs() < 0.01);
    }
}
