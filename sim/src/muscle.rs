//! Hill-type muscle: Millard's force-length and force-velocity curves (pure functions with their
//! derivatives), activation dynamics, and the rigid-tendon musculotendon force with pennation at
//! constant fiber height.
//!
//! The curves are those of Millard et al. 2013 (J Biomech Eng 135(2):021005), as OpenSim's
//! `Millard2012EquilibriumMuscle` uses them: each is a chain of quintic Bezier segments built
//! from a handful of landmark values and slopes (the curves' published default parameters), and
//! continues as a straight line past its ends. See `docs/muscle-model.md` for the construction,
//! the parameters and how the curves are checked against OpenSim.
//!
//! The Beziers are built once and turned into tables of cubic Hermite pieces (exact values and
//! slopes at the knots, equal pieces across the whole domain), so that a curve costs one
//! multiply, a truncation and one cubic in the step; each table has as many pieces as keep it
//! within 1e-7 of its Bezier (`docs/muscle-model.md`, "Evaluation in the step").
//!
//! Velocities are normalized by vmax = `max_contraction_velocity` optimal lengths per second
//! (negative = shortening). By default the tendon is rigid in the step: fiber length follows
//! from the path length, the tendon slack length and the constant fiber height
//! h = Lopt sin(alpha0). [`compliant_tendon_force`] gives the compliant-tendon static
//! equilibrium (Millard's tendon force-length curve), and [`compliant_tendon_parts`] the step's
//! quantities with that tendon, for models that choose it (`muscle_defaults.tendon =
//! "compliant"`).

use std::sync::OnceLock;

/// Active force-length curve is zero below this normalized fiber length (Millard 2013).
pub const ACTIVE_FL_MIN: f64 = 0.4441;
/// Normalized fiber length where the steep and the shallow ascending limbs meet.
pub const ACTIVE_FL_TRANSITION: f64 = 0.73;
/// Active force-length curve is zero above this normalized fiber length (Millard 2013).
pub const ACTIVE_FL_MAX: f64 = 1.8123;
/// Slope of the shallow ascending limb of the active force-length curve.
pub const ACTIVE_FL_SHALLOW_SLOPE: f64 = 0.8616;
/// Curviness of the active force-length curve's corners.
pub const ACTIVE_FL_CURVINESS: f64 = 1.0;
/// Fiber strain where the passive force-length curve leaves zero.
pub const PASSIVE_STRAIN_AT_ZERO: f64 = 0.0;
/// Fiber strain where passive force reaches the maximum isometric force.
pub const PASSIVE_STRAIN_AT_FMAX: f64 = 0.7;
/// Normalized fiber length where passive force reaches the maximum isometric force.
pub const PASSIVE_FL_AT_FMAX: f64 = 1.0 + PASSIVE_STRAIN_AT_FMAX;
/// Slope of the passive curve at the end of its toe (normalized force per normalized length).
pub const PASSIVE_STIFFNESS_LOW: f64 = 0.2;
/// Slope of the passive curve at the maximum isometric force: 2 / (strain at Fmax - strain at 0).
pub const PASSIVE_STIFFNESS_AT_FMAX: f64 = 2.0 / (PASSIVE_STRAIN_AT_FMAX - PASSIVE_STRAIN_AT_ZERO);
/// Curviness of the passive force-length curve.
pub const PASSIVE_CURVINESS: f64 = 0.75;
/// Force-velocity slope at -vmax.
pub const FV_SLOPE_AT_CONCENTRIC_VMAX: f64 = 0.0;
/// Force-velocity slope near -vmax (at -0.9).
pub const FV_SLOPE_NEAR_CONCENTRIC_VMAX: f64 = 0.25;
/// Force-velocity slope at zero velocity.
pub const FV_ISOMETRIC_SLOPE: f64 = 5.0;
/// Force-velocity slope at +vmax.
pub const FV_SLOPE_AT_ECCENTRIC_VMAX: f64 = 0.0;
/// Force-velocity slope near +vmax (at +0.9).
pub const FV_SLOPE_NEAR_ECCENTRIC_VMAX: f64 = 0.15;
/// Force-velocity ceiling for lengthening (Millard 2013: f(+1) = 1.4).
pub const FV_CEILING: f64 = 1.4;
/// Curviness of the shortening half of the force-velocity curve.
pub const FV_CONCENTRIC_CURVINESS: f64 = 0.6;
/// Curviness of the lengthening half of the force-velocity curve.
pub const FV_ECCENTRIC_CURVINESS: f64 = 0.9;
/// Tendon strain at the maximum isometric force (Millard 2013).
pub const TENDON_STRAIN_AT_FMAX: f64 = 0.049;
/// Tendon stiffness at the maximum isometric force: 1.375 / strain at Fmax (normalized).
pub const TENDON_STIFFNESS_AT_FMAX: f64 = 1.375 / TENDON_STRAIN_AT_FMAX;
/// Normalized tendon force where the toe region ends and the linear region starts.
pub const TENDON_FORCE_AT_TOE_END: f64 = 2.0 / 3.0;
/// Curviness of the tendon force-length curve.
pub const TENDON_CURVINESS: f64 = 0.5;

/// How far the Hermite tables may stray from the Beziers (normalized force).
const TABLE_TOLERANCE: f64 = 1e-7;

/// One quintic Bezier segment in the plane: control points `x[i], y[i]`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Quintic {
    x: [f64; 6],
    y: [f64; 6],
}

/// Bernstein basis of degree 5 at `u`.
fn bernstein5(u: f64) -> [f64; 6] {
    let v = 1.0 - u;
    let (u2, v2) = (u * u, v * v);
    [
        v2 * v2 * v,
        5.0 * u * v2 * v2,
        10.0 * u2 * v2 * v,
        10.0 * u2 * u * v2,
        5.0 * u2 * u2 * v,
        u2 * u2 * u,
    ]
}

/// Derivative of the Bernstein basis of degree 5 at `u`.
fn bernstein5_du(u: f64) -> [f64; 6] {
    // d/du of sum p_i B_i = 5 sum (p_{i+1} - p_i) b_i with b the degree-4 basis.
    let v = 1.0 - u;
    let b = [
        v * v * v * v,
        4.0 * u * v * v * v,
        6.0 * u * u * v * v,
        4.0 * u * u * u * v,
        u * u * u * u,
    ];
    let mut d = [0.0; 6];
    for i in 0..5 {
        d[i] -= 5.0 * b[i];
        d[i + 1] += 5.0 * b[i];
    }
    d
}

fn dot6(a: &[f64; 6], b: &[f64; 6]) -> f64 {
    a.iter().zip(b).map(|(p, q)| p * q).sum()
}

impl Quintic {
    /// Millard's corner segment from `(x0, y0)` with slope `d0` to `(x1, y1)` with slope `d1`:
    /// the middle control points sit on the two tangent lines, pairwise coincident, a fraction
    /// `c = 0.1 + 0.8 curviness` of the way from each end to the tangents' intersection.
    fn corner(p0: (f64, f64, f64), p1: (f64, f64, f64), curviness: f64) -> Self {
        let (x0, y0, d0) = p0;
        let (x1, y1, d1) = p1;
        let c = 0.1 + 0.8 * curviness;
        // Intersection of y = y0 + d0 (x - x0) and y = y1 + d1 (x - x1).
        let xc = (y1 - y0 - d1 * x1 + d0 * x0) / (d0 - d1);
        let yc = y0 + d0 * (xc - x0);
        let (xa, ya) = (x0 + c * (xc - x0), y0 + c * (yc - y0));
        let (xb, yb) = (x1 + c * (xc - x1), y1 + c * (yc - y1));
        Quintic {
            x: [x0, xa, xa, xb, xb, x1],
            y: [y0, ya, ya, yb, yb, y1],
        }
    }

    /// The Bezier parameter where the segment's abscissa is `x` (Newton, safeguarded by
    /// bisection; the abscissa is increasing in u for every segment built here).
    fn parameter_at(&self, x: f64) -> f64 {
        let (mut lo, mut hi) = (0.0, 1.0);
        let mut u = ((x - self.x[0]) / (self.x[5] - self.x[0])).clamp(0.0, 1.0);
        for _ in 0..100 {
            let r = dot6(&self.x, &bernstein5(u)) - x;
            if r.abs() < 1e-15 {
                break;
            }
            if r > 0.0 {
                hi = u;
            } else {
                lo = u;
            }
            let dx = dot6(&self.x, &bernstein5_du(u));
            let next = u - r / dx;
            u = if dx > 0.0 && next > lo && next < hi {
                next
            } else {
                0.5 * (lo + hi)
            };
            if hi - lo < 1e-16 {
                break;
            }
        }
        u
    }

    /// Value and slope dy/dx at abscissa `x` inside the segment.
    fn eval(&self, x: f64) -> (f64, f64) {
        let u = self.parameter_at(x);
        let (b, db) = (bernstein5(u), bernstein5_du(u));
        (dot6(&self.y, &b), dot6(&self.y, &db) / dot6(&self.x, &db))
    }
}

/// A curve of Millard's family: quintic Bezier segments joined end to end (values and slopes
/// continuous), continued by straight lines with the end slopes outside.
#[derive(Debug, Clone, PartialEq)]
pub struct BezierCurve {
    segments: Vec<Quintic>,
}

impl BezierCurve {
    /// Segments through the points `(x, y, slope)` in increasing x, one corner per pair.
    fn through(points: &[(f64, f64, f64)], curviness: &[f64]) -> Self {
        let segments = points
            .windows(2)
            .zip(curviness)
            .map(|(w, &c)| Quintic::corner(w[0], w[1], c))
            .collect();
        BezierCurve { segments }
    }

    /// Millard's active force-length curve with minimum value 0 (as the muscle uses it).
    pub fn active_force_length() -> Self {
        let (x0, x1, x2, x3) = (ACTIVE_FL_MIN, ACTIVE_FL_TRANSITION, 1.0, ACTIVE_FL_MAX);
        let slope = ACTIVE_FL_SHALLOW_SLOPE;
        // A plateau of half width 5 % of the optimal length around the peak.
        let dx = 0.05 * x2;
        let xs = x2 - dx;
        let y1 = 1.0 - slope * (xs - x1);
        let steep = 1.25 * y1 / (x1 - x0);
        let x01 = x0 + 0.5 * (x1 - x0);
        let x1s = x1 + 0.5 * (xs - x1);
        let y1s = y1 + 0.5 * (1.0 - y1);
        let x23 = (x2 + dx) + 0.5 * (x3 - (x2 + dx));
        let descending = -1.0 / ((x3 - dx) - (x2 + dx));
        let c = ACTIVE_FL_CURVINESS;
        Self::through(
            &[
                (x0, 0.0, 0.0),
                (x01, 0.5 * y1, steep),
                (x1s, y1s, slope),
                (x2, 1.0, 0.0),
                (x23, 0.5, descending),
                (x3, 0.0, 0.0),
            ],
            &[c; 5],
        )
    }

    /// Millard's passive (fiber) force-length curve with its default parameters.
    pub fn passive_force_length() -> Self {
        let x0 = 1.0 + PASSIVE_STRAIN_AT_ZERO;
        let x1 = 1.0 + PASSIVE_STRAIN_AT_FMAX;
        let (k_low, k_iso) = (PASSIVE_STIFFNESS_LOW, PASSIVE_STIFFNESS_AT_FMAX);
        let dx = (0.1 / k_iso).min(0.1 * (x1 - x0));
        let x_low = x0 + dx;
        let x_foot = x0 + 0.5 * dx;
        let y_low = k_low * (x_low - x_foot);
        Self::through(
            &[(x0, 0.0, 0.0), (x_low, y_low, k_low), (x1, 1.0, k_iso)],
            &[PASSIVE_CURVINESS; 2],
        )
    }

    /// Millard's force-velocity curve with its default parameters.
    pub fn force_velocity() -> Self {
        let (xc, xe) = (-1.0, 1.0);
        let (xnc, xne) = (-0.9, 0.9);
        let ync = 0.5 * (FV_SLOPE_NEAR_CONCENTRIC_VMAX + FV_SLOPE_AT_CONCENTRIC_VMAX) * (xnc - xc);
        let yne = FV_CEILING
            + 0.5 * (FV_SLOPE_NEAR_ECCENTRIC_VMAX + FV_SLOPE_AT_ECCENTRIC_VMAX) * (xne - xe);
        let (cc, ce) = (FV_CONCENTRIC_CURVINESS, FV_ECCENTRIC_CURVINESS);
        Self::through(
            &[
                (xc, 0.0, FV_SLOPE_AT_CONCENTRIC_VMAX),
                (xnc, ync, FV_SLOPE_NEAR_CONCENTRIC_VMAX),
                (0.0, 1.0, FV_ISOMETRIC_SLOPE),
                (xne, yne, FV_SLOPE_NEAR_ECCENTRIC_VMAX),
                (xe, FV_CEILING, FV_SLOPE_AT_ECCENTRIC_VMAX),
            ],
            &[cc, cc, ce, ce],
        )
    }

    /// Millard's tendon force-length curve (argument: tendon length / slack length) with its
    /// default parameters: a toe from zero force at the slack length to
    /// [`TENDON_FORCE_AT_TOE_END`], then the straight line through 1 at strain
    /// [`TENDON_STRAIN_AT_FMAX`] with slope [`TENDON_STIFFNESS_AT_FMAX`].
    pub fn tendon_force_length() -> Self {
        let k = TENDON_STIFFNESS_AT_FMAX;
        let x_iso = 1.0 + TENDON_STRAIN_AT_FMAX;
        let y_toe = TENDON_FORCE_AT_TOE_END;
        let x_toe = (y_toe - 1.0) / k + x_iso;
        let x_foot = 1.0 + 0.1 * (x_toe - 1.0);
        // Corner of the toe: the linear region's line at half the toe force, approached from
        // the foot with the mean slope.
        let y_mid = 0.5 * y_toe;
        let x_mid = (y_mid - 1.0) / k + x_iso;
        let d_mid = y_mid / (x_mid - x_foot);
        let x_ctrl = x_foot + 0.5 * (x_mid - x_foot);
        let y_ctrl = d_mid * (x_ctrl - x_foot);
        Self::through(
            &[(1.0, 0.0, 0.0), (x_ctrl, y_ctrl, d_mid), (x_toe, y_toe, k)],
            &[TENDON_CURVINESS; 2],
        )
    }

    /// Domain of the Bezier segments; outside it the curve is a straight line.
    pub fn domain(&self) -> (f64, f64) {
        (
            self.segments[0].x[0],
            self.segments[self.segments.len() - 1].x[5],
        )
    }

    /// Exact value and slope at `x` (solves for the Bezier parameter: for building tables and
    /// for tests, not for the step).
    pub fn eval(&self, x: f64) -> (f64, f64) {
        let first = &self.segments[0];
        let last = &self.segments[self.segments.len() - 1];
        if x <= first.x[0] {
            let d = (first.y[1] - first.y[0]) / (first.x[1] - first.x[0]);
            return (first.y[0] + d * (x - first.x[0]), d);
        }
        if x >= last.x[5] {
            let d = (last.y[5] - last.y[4]) / (last.x[5] - last.x[4]);
            return (last.y[5] + d * (x - last.x[5]), d);
        }
        let s = self
            .segments
            .iter()
            .position(|s| x <= s.x[5])
            .unwrap_or(self.segments.len() - 1);
        self.segments[s].eval(x)
    }

    /// The table of cubic Hermite pieces of this curve: equal pieces across its domain, as few
    /// as keep the table within `tolerance` of the Bezier at seven points inside every piece
    /// (the piece counts tried grow by about a fifth each time).
    ///
    /// One uniform grid across the Bezier segments, not one per segment: a lookup then needs no
    /// search for its segment. The pieces that straddle a joint are as accurate as the others,
    /// since the curves are C1 there and their curvature changes little. The grid has a knot
    /// at the curve's first landmark of value 1 (the active curve's peak at the optimal length,
    /// the force-velocity curve's isometric point), where the table is then exact, and one at
    /// the domain's upper end, so that the table meets the straight line beyond it with the
    /// exact value and slope. Where the landmark is that end (passive, tendon), the lower end
    /// is a knot as well; otherwise the grid starts at or below it.
    pub fn table(&self, tolerance: f64) -> HermiteTable {
        let (lo, hi) = self.domain();
        let anchor = self
            .segments
            .iter()
            .map(|s| (s.x[5], s.y[5]))
            .find(|&(_, y)| y == 1.0)
            .map_or(hi, |(x, _)| x);
        let mut count = 8usize;
        loop {
            // `left` pieces of width h below the anchor, `right` above it, up to hi.
            let (h, left, right) = if anchor < hi {
                let h = (hi - anchor) / count as f64;
                (h, ((anchor - lo) / h - 1e-9).ceil() as usize, count)
            } else {
                ((hi - lo) / count as f64, count, 0)
            };
            let pieces = left + right;
            let knot_x = |k: usize| match k {
                k if k == left => anchor,
                k if k == pieces && right > 0 => hi,
                0 if right == 0 => lo,
                k => anchor + (k as f64 - left as f64) * h,
            };
            let coef = self.hermite_pieces(pieces, knot_x, h);
            // Stops at the first point off by more than the tolerance (most counts tried fail).
            let within = (0..pieces)
                .flat_map(|k| (1..8).map(move |j| (k, j as f64 / 8.0)))
                .map(|(k, t)| (k, t, anchor + (k as f64 - left as f64 + t) * h))
                .filter(|&(_, _, x)| x > lo && x < hi)
                .all(|(k, t, x)| {
                    let c = &coef[k];
                    let y = c[0] + t * (c[1] + t * (c[2] + t * c[3]));
                    (y - self.eval(x).0).abs() <= tolerance
                });
            if within || pieces >= 65_536 {
                return HermiteTable {
                    lo,
                    hi,
                    low: self.eval(lo),
                    high: self.eval(hi),
                    anchor,
                    anchor_piece: left as f64,
                    inv_h: 1.0 / h,
                    last: i32::try_from(pieces - 1).expect("table size"),
                    last_f: (pieces - 1) as f64,
                    coef,
                };
            }
            count += count.div_ceil(5);
        }
    }

    /// Cubic Hermite pieces between the knots `knot_x(0..=pieces)`, `h` apart: exact values and
    /// slopes at the knots, `[c0, c1, c2, c3]` in the piece's own t in [0, 1].
    fn hermite_pieces(
        &self,
        pieces: usize,
        knot_x: impl Fn(usize) -> f64,
        h: f64,
    ) -> Vec<[f64; 4]> {
        let knot = |k: usize| self.eval(knot_x(k));
        let mut out = Vec::with_capacity(pieces);
        let mut left = knot(0);
        for k in 0..pieces {
            let right = knot(k + 1);
            let (y0, m0, y1, m1) = (left.0, left.1 * h, right.0, right.1 * h);
            out.push([
                y0,
                m0,
                3.0 * (y1 - y0) - 2.0 * m0 - m1,
                2.0 * (y0 - y1) + m0 + m1,
            ]);
            left = right;
        }
        out
    }
}

/// A curve as cubic Hermite pieces on uniform knots across its domain, straight lines outside
/// it: what the step evaluates.
#[derive(Debug, Clone, PartialEq)]
pub struct HermiteTable {
    lo: f64,
    hi: f64,
    /// Value and slope at `lo`.
    low: (f64, f64),
    /// Value and slope at `hi`.
    high: (f64, f64),
    /// The knot where the table is exact (see [`BezierCurve::table`]) and its index.
    anchor: f64,
    anchor_piece: f64,
    /// Pieces per unit of x.
    inv_h: f64,
    /// Index of the last piece (`coef.len() - 1`), and the same as a float.
    last: i32,
    last_f: f64,
    /// `[c0, c1, c2, c3]` of `c0 + c1 t + c2 t^2 + c3 t^3`, t in [0, 1] across a piece.
    coef: Vec<[f64; 4]>,
}

impl HermiteTable {
    /// Number of cubic pieces.
    pub fn len(&self) -> usize {
        self.coef.len()
    }

    /// True when the table has no pieces (never, for the tables built here).
    pub fn is_empty(&self) -> bool {
        self.coef.is_empty()
    }

    /// Value and slope at `x`.
    #[inline(always)]
    pub fn eval(&self, x: f64) -> (f64, f64) {
        if x <= self.lo {
            return (self.low.0 + self.low.1 * (x - self.lo), self.low.1);
        }
        if x >= self.hi {
            return (self.high.0 + self.high.1 * (x - self.hi), self.high.1);
        }
        // The piece (kept within the table against rounding; NaN goes to the first) and the
        // position in it.
        let r = ((x - self.anchor) * self.inv_h + self.anchor_piece).max(0.0);
        let k = (r as i32).min(self.last) as usize;
        let t = r - k as f64;
        let c = &self.coef[k];
        (
            c[0] + t * (c[1] + t * (c[2] + t * c[3])),
            (c[1] + t * (2.0 * c[2] + 3.0 * t * c[3])) * self.inv_h,
        )
    }
}

impl HermiteTable {
    /// [`HermiteTable::eval`] at four abscissae in AVX registers, bit for bit: the piece by
    /// truncation, the four pieces' coefficients loaded and transposed, the cubic and its slope
    /// by the same separate multiplies and adds.
    ///
    /// # Safety
    ///
    /// The CPU must have AVX. Call it only from a function built for AVX (`#[target_feature(enable
    /// = "avx")]`): it is always inlined there, with the look-ups of its neighbours, so that the
    /// processor overlaps them.
    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    pub unsafe fn eval4_avx(&self, x: &[f64; 4]) -> ([f64; 4], [f64; 4]) {
        use std::arch::x86_64::*;
        let xv = _mm256_loadu_pd(x.as_ptr());
        // All four below the domain (e.g. fibers too short for passive force): the straight line
        // alone, as `eval` computes it.
        let low = _mm256_cmp_pd::<_CMP_LE_OQ>(xv, _mm256_set1_pd(self.lo));
        // Every lane's sign bit set (one `vtestpd`).
        if _mm256_testc_pd(low, _mm256_castsi256_pd(_mm256_set1_epi64x(-1))) != 0 {
            let (mut v, d) = ([0.0; 4], [self.low.1; 4]);
            for i in 0..4 {
                v[i] = self.low.0 + self.low.1 * (x[i] - self.lo);
            }
            return (v, d);
        }
        let inv_h = _mm256_set1_pd(self.inv_h);
        // `max` returns its second operand when the first is NaN, as f64::max does.
        let from_anchor = _mm256_mul_pd(_mm256_sub_pd(xv, _mm256_set1_pd(self.anchor)), inv_h);
        let r = _mm256_max_pd(
            _mm256_add_pd(from_anchor, _mm256_set1_pd(self.anchor_piece)),
            _mm256_setzero_pd(),
        );
        let k = _mm256_min_pd(
            _mm256_round_pd::<_MM_FROUND_TO_ZERO>(r),
            _mm256_set1_pd(self.last_f),
        );
        let t = _mm256_sub_pd(r, k);
        let ki = _mm256_cvttpd_epi32(k);
        let row = |i: i32| {
            // SAFETY: 0 <= i <= last < coef.len(): `k` is a whole number clamped to [0, last]
            // above (a NaN abscissa gives 0), so its conversion is exact and in range.
            let c = unsafe { self.coef.get_unchecked(i as usize) };
            _mm256_loadu_pd(c.as_ptr())
        };
        let (r0, r1, r2, r3) = (
            row(_mm_cvtsi128_si32(ki)),
            row(_mm_extract_epi32::<1>(ki)),
            row(_mm_extract_epi32::<2>(ki)),
            row(_mm_extract_epi32::<3>(ki)),
        );
        let (t0, t1) = (_mm256_unpacklo_pd(r0, r1), _mm256_unpackhi_pd(r0, r1));
        let (t2, t3) = (_mm256_unpacklo_pd(r2, r3), _mm256_unpackhi_pd(r2, r3));
        let c0 = _mm256_permute2f128_pd::<0x20>(t0, t2);
        let c1 = _mm256_permute2f128_pd::<0x20>(t1, t3);
        let c2 = _mm256_permute2f128_pd::<0x31>(t0, t2);
        let c3 = _mm256_permute2f128_pd::<0x31>(t1, t3);
        let (add, mul) = (_mm256_add_pd, _mm256_mul_pd);
        let mut value = add(c0, mul(t, add(c1, mul(t, add(c2, mul(t, c3))))));
        let two_c2 = mul(_mm256_set1_pd(2.0), c2);
        let three_t = mul(_mm256_set1_pd(3.0), t);
        let mut slope = mul(add(c1, mul(t, add(two_c2, mul(three_t, c3)))), inv_h);
        // Straight lines outside the domain (the low side last, so that it wins, as in `eval`):
        // value y0 + k (x - x0), slope k; skipped when every lane lies inside.
        let high = _mm256_cmp_pd::<_CMP_GE_OQ>(xv, _mm256_set1_pd(self.hi));
        let outside = _mm256_or_pd(low, high);
        if _mm256_testz_pd(outside, outside) == 0 {
            for (mask, x0, (y0, k)) in [(high, self.hi, self.high), (low, self.lo, self.low)] {
                let k = _mm256_set1_pd(k);
                let line = add(
                    _mm256_set1_pd(y0),
                    mul(k, _mm256_sub_pd(xv, _mm256_set1_pd(x0))),
                );
                value = _mm256_blendv_pd(value, line, mask);
                slope = _mm256_blendv_pd(slope, k, mask);
            }
        }
        let (mut v, mut d) = ([0.0; 4], [0.0; 4]);
        _mm256_storeu_pd(v.as_mut_ptr(), value);
        _mm256_storeu_pd(d.as_mut_ptr(), slope);
        (v, d)
    }
}

/// The four curves' tables, built on first use.
struct Tables {
    active: HermiteTable,
    passive: HermiteTable,
    velocity: HermiteTable,
    tendon: HermiteTable,
}

fn tables() -> &'static Tables {
    static TABLES: OnceLock<Tables> = OnceLock::new();
    TABLES.get_or_init(|| Tables {
        active: BezierCurve::active_force_length().table(TABLE_TOLERANCE),
        passive: BezierCurve::passive_force_length().table(TABLE_TOLERANCE),
        velocity: BezierCurve::force_velocity().table(TABLE_TOLERANCE),
        tendon: BezierCurve::tendon_force_length().table(TABLE_TOLERANCE),
    })
}

/// Normalized active force and its slope at normalized fiber length `l`.
#[inline]
pub fn active_force_length_and_slope(l: f64) -> (f64, f64) {
    tables().active.eval(l)
}

/// Normalized passive force and its slope at normalized fiber length `l`.
#[inline]
pub fn passive_force_length_and_slope(l: f64) -> (f64, f64) {
    tables().passive.eval(l)
}

/// Force-velocity multiplier and its slope at normalized fiber velocity `v`.
#[inline]
pub fn force_velocity_and_slope(v: f64) -> (f64, f64) {
    tables().velocity.eval(v)
}

/// Normalized tendon force and its slope at tendon length / slack length `x`.
#[inline]
pub fn tendon_force_length_and_slope(x: f64) -> (f64, f64) {
    tables().tendon.eval(x)
}

/// Normalized active force at normalized fiber length `l`.
pub fn active_force_length(l: f64) -> f64 {
    active_force_length_and_slope(l).0
}

/// Normalized passive force at normalized fiber length `l`.
pub fn passive_force_length(l: f64) -> f64 {
    passive_force_length_and_slope(l).0
}

/// Force-velocity multiplier at normalized fiber velocity `v` (negative = shortening).
pub fn force_velocity(v: f64) -> f64 {
    force_velocity_and_slope(v).0
}

/// Normalized tendon force at tendon length / slack length `x`.
pub fn tendon_force_length(x: f64) -> f64 {
    tendon_force_length_and_slope(x).0
}

/// Derivative of [`active_force_length`].
pub fn active_force_length_slope(l: f64) -> f64 {
    active_force_length_and_slope(l).1
}

/// Derivative of [`passive_force_length`].
pub fn passive_force_length_slope(l: f64) -> f64 {
    passive_force_length_and_slope(l).1
}

/// Derivative of [`force_velocity`].
pub fn force_velocity_slope(v: f64) -> f64 {
    force_velocity_and_slope(v).1
}

/// Derivative of [`tendon_force_length`].
pub fn tendon_force_length_slope(x: f64) -> f64 {
    tendon_force_length_and_slope(x).1
}

/// Factor `c` of the exact first-order activation update over one step with constant
/// excitation: `a1 = e + (a0 - e) c`, `c = exp(-h / tau)`, with the activation time constant
/// when `e > a0` and the deactivation one otherwise.
#[inline]
pub fn activation_decay(a0: f64, e: f64, h: f64, tau_act: f64, tau_deact: f64) -> f64 {
    let tau = if e > a0 { tau_act } else { tau_deact };
    (-h / tau).exp()
}

/// Activation after one step of length `h` with excitation `e` from activation `a0`.
#[inline]
pub fn activation_step(a0: f64, e: f64, h: f64, tau_act: f64, tau_deact: f64) -> f64 {
    let c = activation_decay(a0, e, h, tau_act, tau_deact);
    e + (a0 - e) * c
}

/// Architecture of one musculotendon unit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MuscleParams {
    /// Maximum isometric force, N.
    pub max_force: f64,
    /// Optimal fiber length, m.
    pub optimal_fiber_length: f64,
    /// Tendon slack length, m.
    pub tendon_slack_length: f64,
    /// Fiber height Lopt sin(alpha0), m.
    pub fiber_height: f64,
    /// Maximum contraction velocity, optimal lengths per second.
    pub vmax: f64,
}

/// Tendon force split into the part scaled by activation and the passive part.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TendonForce {
    /// Force per unit activation along the tendon, N: Fmax fl(l) fv(v) cos(alpha).
    pub active_per_activation: f64,
    /// Passive force along the tendon, N: Fmax fpe(l) cos(alpha).
    pub passive: f64,
    /// Normalized fiber length.
    pub fiber_length: f64,
    /// Normalized fiber velocity.
    pub fiber_velocity: f64,
}

impl TendonForce {
    /// Total tendon force at activation `a`.
    #[inline]
    pub fn total(&self, a: f64) -> f64 {
        a * self.active_per_activation + self.passive
    }
}

/// Tendon force of a rigid-tendon unit at path length `l_mt` and lengthening speed `v_mt`.
pub fn tendon_force(p: &MuscleParams, l_mt: f64, v_mt: f64) -> TendonForce {
    let along = l_mt - p.tendon_slack_length;
    if along <= 0.0 {
        // Slack tendon: no force.
        return TendonForce {
            fiber_length: p.fiber_height / p.optimal_fiber_length,
            ..TendonForce::default()
        };
    }
    let lf = (p.fiber_height * p.fiber_height + along * along).sqrt();
    let cos_a = along / lf;
    let ln = lf / p.optimal_fiber_length;
    let vn = v_mt * cos_a / (p.vmax * p.optimal_fiber_length);
    TendonForce {
        active_per_activation: p.max_force * active_force_length(ln) * force_velocity(vn) * cos_a,
        passive: p.max_force * passive_force_length(ln) * cos_a,
        fiber_length: ln,
        fiber_velocity: vn,
    }
}

/// Everything the step needs from one muscle at one length and speed: the tendon force is
/// `T(a) = a gain + passive`, and its length and speed derivatives are linear in `a` too.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TendonParts {
    /// Tendon force per unit activation, N.
    pub gain: f64,
    /// Passive tendon force, N.
    pub passive: f64,
    /// d gain / d length, N/m.
    pub gain_dl: f64,
    /// d gain / d speed, N s/m.
    pub gain_dv: f64,
    /// d passive / d length, N/m.
    pub passive_dl: f64,
    /// Normalized fiber length.
    pub fiber_length: f64,
}

impl TendonParts {
    /// Tendon force at activation `a`.
    #[inline]
    pub fn force(&self, a: f64) -> f64 {
        a * self.gain + self.passive
    }
    /// dT/dl at activation `a`.
    #[inline]
    pub fn force_dl(&self, a: f64) -> f64 {
        a * self.gain_dl + self.passive_dl
    }
    /// dT/dv at activation `a`.
    #[inline]
    pub fn force_dv(&self, a: f64) -> f64 {
        a * self.gain_dv
    }
}

/// [`TendonParts`] of a rigid-tendon unit at path length `l_mt` and lengthening speed `v_mt`
/// (analytic derivatives; each curve evaluated once).
pub fn tendon_parts(p: &MuscleParams, l_mt: f64, v_mt: f64) -> TendonParts {
    let along = l_mt - p.tendon_slack_length;
    if along <= 0.0 {
        return TendonParts {
            fiber_length: p.fiber_height / p.optimal_fiber_length,
            ..TendonParts::default()
        };
    }
    let h = p.fiber_height;
    let lf = (h * h + along * along).sqrt();
    // Three divisions instead of five (the step's muscles spend a fifth of its time here).
    let inv_lf = 1.0 / lf;
    let cos_a = along * inv_lf;
    let dcos = h * h * (inv_lf * inv_lf * inv_lf);
    let inv_lopt = 1.0 / p.optimal_fiber_length;
    let ln = lf * inv_lopt;
    let vscale = 1.0 / (p.vmax * p.optimal_fiber_length);
    let vn = v_mt * cos_a * vscale;
    let t = tables();
    let ((fl, dfl), (fv, dfv), (fpe, dfpe)) =
        (t.active.eval(ln), t.velocity.eval(vn), t.passive.eval(ln));
    let dln = cos_a * inv_lopt;
    let dvn_dl = v_mt * vscale * dcos;
    let dvn_dv = cos_a * vscale;
    let fm = p.max_force;
    TendonParts {
        gain: fm * fl * fv * cos_a,
        passive: fm * fpe * cos_a,
        gain_dl: fm * (dcos * fl * fv + cos_a * (dfl * dln * fv + fl * dfv * dvn_dl)),
        gain_dv: fm * cos_a * fl * dfv * dvn_dv,
        passive_dl: fm * (dcos * fpe + cos_a * dfpe * dln),
        fiber_length: ln,
    }
}

/// The architecture of many muscles as arrays (one entry per muscle), for [`tendon_parts_batch`].
#[derive(Debug, Clone, Copy)]
pub struct MuscleArrays<'a> {
    /// Maximum isometric forces, N.
    pub max_force: &'a [f64],
    /// Optimal fiber lengths, m.
    pub optimal_fiber_length: &'a [f64],
    /// Tendon slack lengths, m.
    pub tendon_slack_length: &'a [f64],
    /// Fiber heights, m.
    pub fiber_height: &'a [f64],
    /// Maximum contraction velocity (shared), optimal lengths per second.
    pub vmax: f64,
}

impl MuscleArrays<'_> {
    /// Muscle `m`'s parameters.
    pub fn get(&self, m: usize) -> MuscleParams {
        MuscleParams {
            max_force: self.max_force[m],
            optimal_fiber_length: self.optimal_fiber_length[m],
            tendon_slack_length: self.tendon_slack_length[m],
            fiber_height: self.fiber_height[m],
            vmax: self.vmax,
        }
    }
}

/// What [`tendon_parts`] derives from each muscle's constants alone, computed once for
/// [`tendon_parts_batch`] (the same divisions, so the same bits): `1 / l_opt` and
/// `1 / (vmax l_opt)`, one entry per muscle.
#[derive(Debug, Clone, Default)]
pub struct MuscleScales {
    /// One over the optimal fiber length, 1/m.
    pub inverse_optimal_fiber_length: Vec<f64>,
    /// One over the maximum contraction velocity, s/m.
    pub velocity_scale: Vec<f64>,
}

impl MuscleScales {
    /// The scales of the muscles of `p`.
    pub fn new(p: &MuscleArrays) -> Self {
        let lopt = p.optimal_fiber_length;
        Self {
            inverse_optimal_fiber_length: lopt.iter().map(|l| 1.0 / l).collect(),
            velocity_scale: lopt.iter().map(|l| 1.0 / (p.vmax * l)).collect(),
        }
    }
}

/// Muscles per pass of [`tendon_parts_batch`].
const BATCH: usize = 8;

/// [`tendon_parts`] of every muscle, `out[m] = tendon_parts(p.get(m), l_mt[m], v_mt[m])`, bit
/// for bit: the same operations in the same order, arranged eight muscles at a time, so that the
/// square roots and divisions of eight muscles run as vector instructions and their table
/// look-ups, independent of each other, overlap in the processor (one muscle at a time, each
/// muscle's chain of square root, division, look-up and products was mostly latency). Built for
/// AVX when the CPU has it (detected at run time); the portable build otherwise.
pub fn tendon_parts_batch(
    p: &MuscleArrays,
    scales: &MuscleScales,
    l_mt: &[f64],
    v_mt: &[f64],
    out: &mut [TendonParts],
) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx") {
        // SAFETY: the CPU supports AVX (checked just above).
        unsafe { tendon_parts_batch_avx(p, scales, l_mt, v_mt, out) };
        return;
    }
    tendon_parts_batch_inline(p, scales, l_mt, v_mt, out, |table, x| {
        let (mut v, mut d) = ([0.0; BATCH], [0.0; BATCH]);
        for i in 0..BATCH {
            (v[i], d[i]) = table.eval(x[i]);
        }
        (v, d)
    });
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
unsafe fn tendon_parts_batch_avx(
    p: &MuscleArrays,
    scales: &MuscleScales,
    l_mt: &[f64],
    v_mt: &[f64],
    out: &mut [TendonParts],
) {
    // SAFETY (of the closure): this function only runs where the CPU has AVX.
    let lookup = |table: &HermiteTable, x: &[f64; BATCH]| unsafe { curve_lookups_avx(table, x) };
    tendon_parts_batch_inline(p, scales, l_mt, v_mt, out, lookup);
}

/// One curve at a batch of abscissae, four at a time. Not inlined, so that a profile shows what
/// the curves cost (docs/benchmarks.md).
///
/// # Safety
///
/// The CPU must have AVX.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
#[inline(never)]
unsafe fn curve_lookups_avx(
    table: &HermiteTable,
    x: &[f64; BATCH],
) -> ([f64; BATCH], [f64; BATCH]) {
    let (mut v, mut d) = ([0.0; BATCH], [0.0; BATCH]);
    for i in (0..BATCH).step_by(4) {
        let (vi, di) = table.eval4_avx(x[i..i + 4].try_into().expect("four"));
        v[i..i + 4].copy_from_slice(&vi);
        d[i..i + 4].copy_from_slice(&di);
    }
    (v, d)
}

#[inline(always)]
fn tendon_parts_batch_inline(
    p: &MuscleArrays,
    scales: &MuscleScales,
    l_mt: &[f64],
    v_mt: &[f64],
    out: &mut [TendonParts],
    lookup: impl Fn(&HermiteTable, &[f64; BATCH]) -> ([f64; BATCH], [f64; BATCH]),
) {
    let n = out.len();
    let full = n - n % BATCH;
    let t = tables();
    for start in (0..full).step_by(BATCH) {
        let r = start..start + BATCH;
        let lane = |s: &[f64]| -> [f64; BATCH] { s[r.clone()].try_into().expect("eight") };
        let (l, v) = (lane(l_mt), lane(v_mt));
        let (ls, h, lopt, fm) = (
            lane(p.tendon_slack_length),
            lane(p.fiber_height),
            lane(p.optimal_fiber_length),
            lane(p.max_force),
        );
        let (inv_lopt, vscale) = (
            lane(&scales.inverse_optimal_fiber_length),
            lane(&scales.velocity_scale),
        );
        let mut along = [0.0; BATCH];
        let mut cos_a = [0.0; BATCH];
        let mut dcos = [0.0; BATCH];
        let mut ln = [0.0; BATCH];
        let mut vn = [0.0; BATCH];
        for i in 0..BATCH {
            along[i] = l[i] - ls[i];
            let lf = (h[i] * h[i] + along[i] * along[i]).sqrt();
            let inv_lf = 1.0 / lf;
            cos_a[i] = along[i] * inv_lf;
            dcos[i] = h[i] * h[i] * (inv_lf * inv_lf * inv_lf);
            ln[i] = lf * inv_lopt[i];
            vn[i] = v[i] * cos_a[i] * vscale[i];
        }
        // The look-ups (for a slack muscle too: its result is discarded below).
        let (fl, fv, fpe) = (
            lookup(&t.active, &ln),
            lookup(&t.velocity, &vn),
            lookup(&t.passive, &ln),
        );
        let outs: &mut [TendonParts; BATCH] =
            (&mut out[start..start + BATCH]).try_into().expect("eight");
        for i in 0..BATCH {
            outs[i] = if along[i] <= 0.0 {
                TendonParts {
                    fiber_length: h[i] / lopt[i],
                    ..TendonParts::default()
                }
            } else {
                let (fl, dfl, fv, dfv, fpe, dfpe) =
                    (fl.0[i], fl.1[i], fv.0[i], fv.1[i], fpe.0[i], fpe.1[i]);
                let (cos_a, dcos) = (cos_a[i], dcos[i]);
                let dln = cos_a * inv_lopt[i];
                let dvn_dl = v[i] * vscale[i] * dcos;
                let dvn_dv = cos_a * vscale[i];
                let fm = fm[i];
                TendonParts {
                    gain: fm * fl * fv * cos_a,
                    passive: fm * fpe * cos_a,
                    gain_dl: fm * (dcos * fl * fv + cos_a * (dfl * dln * fv + fl * dfv * dvn_dl)),
                    gain_dv: fm * cos_a * fl * dfv * dvn_dv,
                    passive_dl: fm * (dcos * fpe + cos_a * dfpe * dln),
                    fiber_length: ln[i],
                }
            };
        }
    }
    for m in full..n {
        out[m] = tendon_parts(&p.get(m), l_mt[m], v_mt[m]);
    }
}

/// Static equilibrium of a unit with a compliant tendon (Millard's tendon force-length curve).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TendonEquilibrium {
    /// Tendon force, N (equal to the fiber force along the tendon).
    pub force: f64,
    /// Normalized fiber length.
    pub fiber_length: f64,
    /// Tendon strain, (tendon length - slack length) / slack length.
    pub tendon_strain: f64,
}

/// The fiber's length along the tendon (m) at the static equilibrium of a compliant-tendon unit
/// at path length `l_mt` > slack length and activation `a`: where the tendon force
/// `ft(l_T / Ls)` equals the fiber force along the tendon `(a fl(l) + fpe(l)) cos(alpha)`
/// (normalized by Fmax), with `l_mt = l_T + l_f cos(alpha)` and the fiber height constant.
/// Where several equilibria exist (fibers on the descending limb) the one with the longest fiber,
/// closest to the rigid tendon's, is taken. Safeguarded Newton: the bracket always holds a sign
/// change, Newton steps that leave it are replaced by bisection.
fn equilibrium_along(p: &MuscleParams, l_mt: f64, a: f64) -> f64 {
    let ls = p.tendon_slack_length;
    let (h, lopt) = (p.fiber_height, p.optimal_fiber_length);
    let t = tables();
    // Residual (tendon minus fiber, normalized force) and its derivative in x.
    let residual = |x: f64| {
        let lf = (h * h + x * x).sqrt();
        let (cos_a, ln) = (x / lf, lf / lopt);
        let ((fl, dfl), (fpe, dfpe)) = (t.active.eval(ln), t.passive.eval(ln));
        let (ft, dft) = t.tendon.eval((l_mt - x) / ls);
        let fiber = (a * fl + fpe) * cos_a;
        let dfiber =
            (a * dfl + dfpe) * cos_a * cos_a / lopt + (a * fl + fpe) * h * h / (lf * lf * lf);
        (ft - fiber, -dft / ls - dfiber)
    };
    // residual(x_max) = -fiber force <= 0 (the tendon at its slack length). Walk down from there
    // until the residual turns positive: the bracket of the longest-fiber equilibrium.
    let mut hi = l_mt - ls;
    let mut lo = hi;
    let step = 0.02 * (lopt + ls);
    loop {
        lo = (lo - step).max(0.0);
        if residual(lo).0 > 0.0 || lo == 0.0 {
            break;
        }
        hi = lo;
    }
    let mut x = 0.5 * (lo + hi);
    for _ in 0..100 {
        let (r, dr) = residual(x);
        if r > 0.0 {
            lo = x;
        } else {
            hi = x;
        }
        if r.abs() < 1e-13 || hi - lo < 1e-15 * (1.0 + l_mt) {
            break;
        }
        let next = x - r / dr;
        x = if dr < 0.0 && next > lo && next < hi {
            next
        } else {
            0.5 * (lo + hi)
        };
    }
    x
}

/// Tendon force of a unit with a compliant tendon at rest (fiber velocity zero), activation `a`
/// and path length `l_mt`: Millard's equilibrium of tendon and fiber (see
/// [`compliant_tendon_parts`]).
pub fn compliant_tendon_force(p: &MuscleParams, l_mt: f64, a: f64) -> TendonEquilibrium {
    let ls = p.tendon_slack_length;
    if ls <= 0.0 || l_mt <= ls {
        let rigid = tendon_force(p, l_mt, 0.0);
        return TendonEquilibrium {
            force: rigid.total(a),
            fiber_length: rigid.fiber_length,
            tendon_strain: 0.0,
        };
    }
    let x = equilibrium_along(p, l_mt, a);
    let h = p.fiber_height;
    let lf = (h * h + x * x).sqrt();
    let ln = lf / p.optimal_fiber_length;
    TendonEquilibrium {
        force: p.max_force * (a * active_force_length(ln) + passive_force_length(ln)) * (x / lf),
        fiber_length: ln,
        tendon_strain: (l_mt - x) / ls - 1.0,
    }
}

/// [`TendonParts`] of a unit with a compliant tendon at path length `l_mt`, lengthening speed
/// `v_mt` and activation `a` (quasi-static): the fiber sits at the static equilibrium of tendon
/// and fiber at activation `a` ([`compliant_tendon_force`]); the path's speed is shared between
/// tendon and fiber as between two springs in series (the fiber's share `kT / (kT + kF)`, kT and
/// kF the tendon's and the fiber's stiffness along the path, at most 10), and the fiber's
/// share of the speed sets the force-velocity factor. `gain` and `passive` are the active and
/// passive fiber forces along the tendon at that fiber length, so `force(a)` is the tendon force
/// at activation `a` (exact at rest); the length derivatives are the series stiffness's.
pub fn compliant_tendon_parts(p: &MuscleParams, l_mt: f64, v_mt: f64, a: f64) -> TendonParts {
    let ls = p.tendon_slack_length;
    if ls <= 0.0 || l_mt <= ls {
        return tendon_parts(p, l_mt, v_mt);
    }
    let x = equilibrium_along(p, l_mt, a);
    let (h, lopt) = (p.fiber_height, p.optimal_fiber_length);
    let t = tables();
    let lf = (h * h + x * x).sqrt();
    let cos_a = x / lf;
    // d cos / dx and d ln / dx along the tendon.
    let dcos = h * h / (lf * lf * lf);
    let dln = cos_a / lopt;
    let ln = lf / lopt;
    let ((fl, dfl), (fpe, dfpe)) = (t.active.eval(ln), t.passive.eval(ln));
    let kt = t.tendon.eval((l_mt - x) / ls).1 / ls;
    let kf = (a * dfl + dfpe) * dln * cos_a + (a * fl + fpe) * dcos;
    // Share of a path length change taken by the fiber (dx / dl_mt at equilibrium).
    // Above 1 on the descending limb (the fiber's stiffness is negative); capped at 10 where the
    // two stiffnesses nearly cancel.
    let share = if kt > 0.0 {
        kt / (kt + kf).max(0.1 * kt)
    } else {
        0.0
    };
    let vscale = 1.0 / (p.vmax * lopt);
    let vn = v_mt * share * cos_a * vscale;
    let (fv, dfv) = t.velocity.eval(vn);
    let fm = p.max_force;
    TendonParts {
        gain: fm * fl * fv * cos_a,
        passive: fm * fpe * cos_a,
        gain_dl: fm * (dfl * dln * cos_a + fl * dcos) * fv * share
            + fm * fl * cos_a * dfv * v_mt * share * share * dcos * vscale,
        gain_dv: fm * fl * cos_a * dfv * share * cos_a * vscale,
        passive_dl: fm * (dfpe * dln * cos_a + fpe * dcos) * share,
        fiber_length: ln,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Abscissae for the look-up checks: a dense grid across and beyond each curve's domain,
    /// every knot and both ends of the domain with their neighbouring floats, and NaN.
    fn probe_points(t: &HermiteTable) -> Vec<f64> {
        let (lo, hi) = (t.lo, t.hi);
        let mut xs: Vec<f64> = (0..=4000)
            .map(|i| lo - 0.2 * (hi - lo) + 1.4 * (hi - lo) * i as f64 / 4000.0)
            .collect();
        let knots = (0..=t.len()).map(|k| t.anchor + (k as f64 - t.anchor_piece) / t.inv_h);
        for x in knots.chain([lo, hi]) {
            xs.extend([
                x,
                f64::from_bits(x.to_bits().wrapping_add(1)),
                f64::from_bits(x.to_bits().wrapping_sub(1)),
            ]);
        }
        xs.push(f64::NAN);
        xs
    }

    #[test]
    #[cfg(target_arch = "x86_64")]
    fn four_lane_look_up_is_bit_identical_to_eval() {
        if !std::arch::is_x86_feature_detected!("avx") {
            return;
        }
        let t = tables();
        for table in [&t.active, &t.passive, &t.velocity, &t.tendon] {
            let xs = probe_points(table);
            for chunk in xs.chunks(4) {
                let mut x = [0.5; 4];
                x[..chunk.len()].copy_from_slice(chunk);
                // SAFETY: the CPU has AVX (checked above); eval4_avx needs nothing else.
                let (v, d) = unsafe { eval4_in_avx(table, &x) };
                for i in 0..4 {
                    let (ve, de) = table.eval(x[i]);
                    assert_eq!(v[i].to_bits(), ve.to_bits(), "value at {}", x[i]);
                    assert_eq!(d[i].to_bits(), de.to_bits(), "slope at {}", x[i]);
                }
            }
        }
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx")]
    unsafe fn eval4_in_avx(t: &HermiteTable, x: &[f64; 4]) -> ([f64; 4], [f64; 4]) {
        t.eval4_avx(x)
    }

    #[test]
    fn batch_is_bit_identical_to_one_muscle_at_a_time() {
        // 37 muscles (four batches of eight and a tail), slack and stretched, shortening and
        // lengthening, some beyond the curves' domains.
        let n = 37;
        let f = |i: usize, a: f64, b: f64| a + (b - a) * ((i * 7919 % 97) as f64 / 96.0);
        let max_force: Vec<f64> = (0..n).map(|i| f(i, 20.0, 400.0)).collect();
        let lopt: Vec<f64> = (0..n).map(|i| f(i + 3, 0.02, 0.15)).collect();
        let slack: Vec<f64> = (0..n).map(|i| f(i + 5, 0.0, 0.12)).collect();
        let height: Vec<f64> = (0..n)
            .map(|i| lopt[i] * f(i + 11, 0.0, 0.4).sin())
            .collect();
        let arrays = MuscleArrays {
            max_force: &max_force,
            optimal_fiber_length: &lopt,
            tendon_slack_length: &slack,
            fiber_height: &height,
            vmax: 10.0,
        };
        let l_mt: Vec<f64> = (0..n)
            .map(|i| slack[i] + lopt[i] * f(i + 17, -0.3, 2.2))
            .collect();
        let v_mt: Vec<f64> = (0..n).map(|i| lopt[i] * f(i + 23, -14.0, 14.0)).collect();
        let mut out = vec![TendonParts::default(); n];
        tendon_parts_batch(&arrays, &MuscleScales::new(&arrays), &l_mt, &v_mt, &mut out);
        let bits = |p: &TendonParts| {
            [
                p.gain,
                p.passive,
                p.gain_dl,
                p.gain_dv,
                p.passive_dl,
                p.fiber_length,
            ]
            .map(f64::to_bits)
        };
        for m in 0..n {
            let one = tendon_parts(&arrays.get(m), l_mt[m], v_mt[m]);
            assert_eq!(bits(&out[m]), bits(&one), "muscle {m}");
        }
        assert!(
            out.iter().any(|p| p.gain == 0.0 && p.passive == 0.0),
            "a slack muscle"
        );
    }

    #[test]
    fn analytic_derivatives_match_finite_differences() {
        let p = MuscleParams {
            max_force: 300.0,
            optimal_fiber_length: 0.08,
            tendon_slack_length: 0.05,
            fiber_height: 0.08 * 0.2f64.sin(),
            vmax: 10.0,
        };
        for &(l, v) in &[
            (0.12, 0.0),
            (0.13, -0.3),
            (0.14, 0.2),
            (0.17, 0.05),
            (0.10, -0.05),
        ] {
            for &a in &[0.0, 0.4, 1.0] {
                let parts = tendon_parts(&p, l, v);
                let (t, t_l, t_v) = (parts.force(a), parts.force_dl(a), parts.force_dv(a));
                assert!((t - tendon_force(&p, l, v).total(a)).abs() < 1e-9 * (1.0 + t.abs()));
                let e = 1e-7;
                let fd_l = (tendon_force(&p, l + e, v).total(a)
                    - tendon_force(&p, l - e, v).total(a))
                    / (2.0 * e);
                let fd_v = (tendon_force(&p, l, v + e).total(a)
                    - tendon_force(&p, l, v - e).total(a))
                    / (2.0 * e);
                let scale = 1.0 + t.abs() * 100.0;
                assert!(
                    (t_l - fd_l).abs() < 1e-4 * scale,
                    "dT/dl {t_l} vs {fd_l} at {l} {v} {a}"
                );
                assert!(
                    (t_v - fd_v).abs() < 1e-4 * scale,
                    "dT/dv {t_v} vs {fd_v} at {l} {v} {a}"
                );
            }
        }
    }

    type Curve = fn(f64) -> (f64, f64);

    /// Each curve with a range that covers its domain and both straight continuations.
    fn curves() -> [(&'static str, Curve, BezierCurve, f64, f64); 4] {
        [
            (
                "active",
                active_force_length_and_slope,
                BezierCurve::active_force_length(),
                0.3,
                2.0,
            ),
            (
                "passive",
                passive_force_length_and_slope,
                BezierCurve::passive_force_length(),
                0.8,
                2.0,
            ),
            (
                "velocity",
                force_velocity_and_slope,
                BezierCurve::force_velocity(),
                -1.5,
                1.5,
            ),
            (
                "tendon",
                tendon_force_length_and_slope,
                BezierCurve::tendon_force_length(),
                0.95,
                1.1,
            ),
        ]
    }

    #[test]
    fn curve_slopes_match_finite_differences() {
        for (name, f, _, lo, hi) in curves() {
            let n = 20_000;
            let mut worst: f64 = 0.0;
            for k in 0..=n {
                let x = lo + (hi - lo) * k as f64 / n as f64;
                let e = 1e-6;
                let fd = (f(x + e).0 - f(x - e).0) / (2.0 * e);
                let d = f(x).1;
                worst = worst.max((d - fd).abs() / (1.0 + d.abs()));
            }
            assert!(
                worst < 1e-5,
                "{name}: slope off finite differences by {worst}"
            );
        }
    }

    #[test]
    fn tables_equal_the_beziers() {
        for (name, f, curve, lo, hi) in curves() {
            let n = 50_000;
            let (mut dv, mut ds): (f64, f64) = (0.0, 0.0);
            for k in 0..=n {
                let x = lo + (hi - lo) * (k as f64 + 0.37) / n as f64;
                let (y, d) = f(x);
                let (ye, de) = curve.eval(x);
                dv = dv.max((y - ye).abs());
                ds = ds.max((d - de).abs() / (1.0 + de.abs()));
            }
            println!(
                "{name}: {} pieces; table vs Bezier: value {dv:.2e}, slope {ds:.2e}",
                curve.table(TABLE_TOLERANCE).len()
            );
            assert!(
                dv < 1.5 * TABLE_TOLERANCE,
                "{name}: table value off the Bezier by {dv}"
            );
            assert!(ds < 1e-3, "{name}: table slope off the Bezier by {ds}");
        }
    }

    #[test]
    fn tables_are_exact_at_the_landmarks_of_value_one() {
        let t = tables();
        // The active curve's peak (optimal fiber length) and the isometric point of the
        // force-velocity curve are knots: value and slope exact.
        assert_eq!(t.active.eval(1.0), (1.0, 0.0));
        let (fv, dfv) = t.velocity.eval(0.0);
        assert_eq!(fv, 1.0);
        assert!((dfv - BezierCurve::force_velocity().eval(0.0).1).abs() < 1e-12 * dfv.abs());
        // The passive curve reaches 1 at its domain's end, where it meets the straight line.
        let (lo, hi) = BezierCurve::passive_force_length().domain();
        assert_eq!(t.passive.eval(hi).0, 1.0);
        assert_eq!(t.passive.eval(lo).0, 0.0);
    }

    #[test]
    fn curves_are_c1_at_the_bezier_joints() {
        for (name, f, curve, _, _) in curves() {
            for s in &curve.segments {
                let x = s.x[5];
                let e = 1e-9;
                let (a, b) = (f(x - e), f(x + e));
                assert!((a.0 - b.0).abs() < 1e-7, "{name}: value jumps at {x}");
                assert!(
                    (a.1 - b.1).abs() < 1e-5 * (1.0 + a.1.abs()),
                    "{name}: slope jumps at {x}: {} {}",
                    a.1,
                    b.1
                );
            }
        }
    }

    /// Values of OpenSim 4.6's curves (`ActiveForceLengthCurve` with minimum value 0,
    /// `FiberForceLengthCurve`, `ForceVelocityCurve`, `TendonForceLengthCurve`, defaults),
    /// rounded as printed in docs/muscle-model.md.
    #[test]
    fn curves_match_millards_published_values() {
        let active = [
            (0.3, 0.0),
            (0.45, 0.0),
            (0.5, 0.0985),
            (0.6, 0.451),
            (0.7, 0.767),
            (0.73, 0.806),
            (0.8, 0.871),
            (0.9, 0.957),
            (1.0, 1.0),
            (1.2, 0.824),
            (1.4, 0.544),
            (1.6, 0.263),
            (1.8, 0.001),
            (1.8123, 0.0),
            (2.0, 0.0),
        ];
        for (x, y) in active {
            let v = active_force_length(x);
            assert!((v - y).abs() < 6e-4, "active fl at {x}: {v} vs {y}");
        }
        for (x, y) in [
            (0.9, 0.0),
            (1.0, 0.0),
            (1.2, 0.050),
            (1.4, 0.263),
            (1.6, 0.717),
            (1.7, 1.0),
        ] {
            let v = passive_force_length(x);
            assert!((v - y).abs() < 6e-4, "passive fl at {x}: {v} vs {y}");
        }
        for (x, y) in [
            (-1.2, 0.0),
            (-1.0, 0.0),
            (-0.5, 0.158),
            (-0.25, 0.387),
            (0.0, 1.0),
            (0.25, 1.283),
            (0.5, 1.331),
            (1.0, FV_CEILING),
            (1.5, FV_CEILING),
        ] {
            let v = force_velocity(x);
            assert!((v - y).abs() < 6e-4, "force-velocity at {x}: {v} vs {y}");
        }
        assert!((force_velocity_slope(0.0) - FV_ISOMETRIC_SLOPE).abs() < 1e-9);
        assert!((passive_force_length_slope(1.7) - PASSIVE_STIFFNESS_AT_FMAX).abs() < 1e-9);
        // Tendon: zero at slack length, 1 at 4.9 % strain, linear beyond the toe.
        assert_eq!(tendon_force_length(1.0), 0.0);
        assert!((tendon_force_length(1.0 + TENDON_STRAIN_AT_FMAX) - 1.0).abs() < 1e-9);
        assert!((tendon_force_length_slope(1.06) - TENDON_STIFFNESS_AT_FMAX).abs() < 1e-9);
    }

    #[test]
    fn compliant_parts_agree_with_the_equilibrium_and_its_slope() {
        let lopt = 0.05;
        let p = MuscleParams {
            max_force: 400.0,
            optimal_fiber_length: lopt,
            tendon_slack_length: 2.1 * lopt,
            fiber_height: lopt * 0.1f64.sin(),
            vmax: 10.0,
        };
        for ln in [0.7, 0.9, 1.0, 1.1, 1.3] {
            let l = p.tendon_slack_length + ln * lopt;
            for a in [0.0, 0.05, 0.4, 1.0] {
                let parts = compliant_tendon_parts(&p, l, 0.0, a);
                let eq = compliant_tendon_force(&p, l, a);
                assert!((parts.force(a) - eq.force).abs() < 1e-9 * p.max_force);
                // At rest the length derivative is the slope of the equilibrium force.
                let e = 1e-7;
                let fd = (compliant_tendon_force(&p, l + e, a).force
                    - compliant_tendon_force(&p, l - e, a).force)
                    / (2.0 * e);
                let d = parts.force_dl(a);
                assert!(
                    (d - fd).abs() < 1e-4 * (1.0 + fd.abs()),
                    "dT/dl {d} vs {fd} at {ln} {a}"
                );
                // Lengthening raises the force, shortening lowers it.
                if a > 0.0 {
                    let up = compliant_tendon_parts(&p, l, 0.05, a).force(a);
                    let down = compliant_tendon_parts(&p, l, -0.05, a).force(a);
                    assert!(down < parts.force(a) && parts.force(a) < up);
                }
            }
        }
    }

    #[test]
    fn compliant_tendon_balances_tendon_and_fiber() {
        let lopt = 0.05;
        let alpha: f64 = 0.1;
        for rho in [0.3, 1.1, 2.1] {
            let p = MuscleParams {
                max_force: 500.0,
                optimal_fiber_length: lopt,
                tendon_slack_length: rho * lopt,
                fiber_height: lopt * alpha.sin(),
                vmax: 10.0,
            };
            for ln in [0.8, 1.0, 1.2] {
                let l_mt = p.tendon_slack_length + ln * lopt * alpha.cos();
                for a in [0.01, 0.3, 1.0] {
                    let eq = compliant_tendon_force(&p, l_mt, a);
                    let rigid_parts = tendon_force(&p, l_mt, 0.0);
                    let rigid = rigid_parts.total(a);
                    // The tendon carries the force at its strain, and the fiber is shorter than
                    // the rigid tendon's.
                    let ft = p.max_force * tendon_force_length(1.0 + eq.tendon_strain);
                    assert!((ft - eq.force).abs() < 1e-6 * p.max_force, "{rho} {ln} {a}");
                    assert!(eq.fiber_length <= rigid_parts.fiber_length + 1e-12);
                    assert!(eq.tendon_strain >= 0.0 && eq.tendon_strain < 0.06);
                    // Geometry closes: l_mt = tendon + fiber along it.
                    let lf = eq.fiber_length * lopt;
                    let along = (lf * lf - p.fiber_height * p.fiber_height).sqrt();
                    let back = p.tendon_slack_length * (1.0 + eq.tendon_strain) + along;
                    assert!((back - l_mt).abs() < 1e-9);
                    if rigid_parts.fiber_length <= 1.0 {
                        assert!(eq.force <= rigid + 1e-9, "{rho} {ln} {a}");
                    }
                }
            }
        }
    }

    #[test]
    fn activation_follows_first_order_dynamics() {
        let (ta, td, h) = (0.01, 0.04, 0.01);
        let a = activation_step(0.0, 1.0, h, ta, td);
        assert!((a - (1.0 - (-1.0f64).exp())).abs() < 1e-12);
        let d = activation_step(1.0, 0.0, h, ta, td);
        assert!((d - (-0.25f64).exp()).abs() < 1e-12);
        // Many steps converge to the excitation and never overshoot.
        let mut x = 0.0;
        for _ in 0..100 {
            x = activation_step(x, 0.6, h, ta, td);
            assert!(x <= 0.6);
        }
        assert!((x - 0.6).abs() < 1e-9);
    }

    #[test]
    fn pennation_reduces_tendon_force() {
        let lopt = 0.1;
        let p0 = MuscleParams {
            max_force: 100.0,
            optimal_fiber_length: lopt,
            tendon_slack_length: 0.05,
            fiber_height: 0.0,
            vmax: 10.0,
        };
        let alpha = 15f64.to_radians();
        let p1 = MuscleParams {
            fiber_height: lopt * alpha.sin(),
            ..p0
        };
        // At optimal fiber length the tendon force is Fmax cos(alpha).
        let f0 = tendon_force(&p0, 0.05 + lopt, 0.0);
        let f1 = tendon_force(&p1, 0.05 + lopt * alpha.cos(), 0.0);
        assert!((f0.active_per_activation - 100.0).abs() < 1e-9);
        assert!((f1.active_per_activation - 100.0 * alpha.cos()).abs() < 1e-9);
        // Slack tendon pulls nothing.
        assert_eq!(tendon_force(&p0, 0.04, 0.0).total(1.0), 0.0);
    }
}
