//! The published numbers of Kumar & Barth that `softctl reproduce` compares against, in one
//! place, each with where it is printed in the paper.

/// Table I: static-map RMSE (mm) per degree d = 1-4: x, y, z, total.
pub const TABLE_I: [[f64; 4]; 4] = [
    [9.12, 9.30, 17.37, 21.71],
    [7.94, 8.34, 5.79, 12.89],
    [6.16, 6.60, 5.61, 10.63],
    [5.00, 5.72, 5.62, 9.45],
];

/// Section III-A: equilibria from the 500 s staircase.
pub const EQUILIBRIA: usize = 161;

/// Section III-A: length of the staircase training record, s.
pub const STAIRCASE_SECONDS: f64 = 500.0;

/// Section II-B, Fig. 2: the workspace half-ellipsoid, mm (x, y extents; z height).
pub const WORKSPACE: [f64; 3] = [195.0, 200.0, 63.0];

/// Section IV-C: ρ(A) of the identified residual model.
pub const RHO_A: f64 = 0.9540;

/// The gains of every tracking experiment of Section IV (K_P, K_I magnitudes).
pub const GAINS: (f64, f64) = (2.0, 5.0);

/// Table II: trajectory, speed (mm/s), average RMSE (mm) over three trials.
pub const TABLE_II: [(&str, f64, f64); 5] = [
    ("helix", 10.0, 1.09),
    ("helix", 100.0, 9.47),
    ("lemniscate", 10.0, 1.36),
    ("lemniscate", 100.0, 6.60),
    ("staircase", 6.5, 1.79),
];

/// Table III: trajectory, speed (mm/s), RMSE (mm) for FF only, FB only, FF+FB.
pub const TABLE_III: [(&str, f64, [f64; 3]); 3] = [
    ("helix", 25.0, [18.43, 7.14, 2.14]),
    ("lemniscate", 25.0, [19.81, 6.57, 2.37]),
    ("staircase", 6.5, [20.67, 5.14, 1.94]),
];

/// Section IV-B, Fig. 9: user-guided motions: name, peak reference acceleration (m/s²),
/// RMSE (mm).
pub const USER_MOTION: [(&str, f64, f64); 2] = [("smooth", 9.18, 10.1), ("step-like", 25.92, 16.8)];

/// Section IV-B, Fig. 10: the obstacle layer's inner and outer distances, mm, and the
/// number of times the nominal reference is displaced.
pub const OBSTACLE: (f64, f64, usize) = (25.0, 100.0, 4);

/// Section IV-C, Fig. 11: the representative magnitudes (K_P, K_I) and the regime the
/// paper predicted and observed for each.
pub const MAGNITUDES: [(f64, f64, &str); 3] = [
    (2.0, 10.0, "stable"),
    (5.0, 5.0, "marginal"),
    (10.0, 1.0, "unstable"),
];
