//! Plane geometry for the world: vectors, wall segments, and the three queries the physics
//! needs (convex polygon against segment overlap, segment-to-segment distance, ray casting).
//! Everything is plain `f64` arithmetic with no allocation, so it is cheap enough to run a
//! thousand times per simulated second.

/// A point or direction in the plane (centimetres).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Vec2 {
    /// x (east).
    pub x: f64,
    /// y (north).
    pub y: f64,
}

impl Vec2 {
    /// A vector from its coordinates.
    pub const fn new(x: f64, y: f64) -> Self {
        Vec2 { x, y }
    }
    /// Sum.
    pub fn plus(self, o: Vec2) -> Vec2 {
        Vec2::new(self.x + o.x, self.y + o.y)
    }
    /// Difference.
    pub fn minus(self, o: Vec2) -> Vec2 {
        Vec2::new(self.x - o.x, self.y - o.y)
    }
    /// Scaled by `k`.
    pub fn scale(self, k: f64) -> Vec2 {
        Vec2::new(self.x * k, self.y * k)
    }
    /// Dot product.
    pub fn dot(self, o: Vec2) -> f64 {
        self.x * o.x + self.y * o.y
    }
    /// z of the cross product.
    pub fn cross(self, o: Vec2) -> f64 {
        self.x * o.y - self.y * o.x
    }
    /// Length.
    pub fn len(self) -> f64 {
        // Not `hypot`: its overflow care costs more than the rest of a physics step.
        (self.x * self.x + self.y * self.y).sqrt()
    }
    /// Rotated counter-clockwise by the angle whose cosine and sine are given.
    pub fn rotate(self, cos: f64, sin: f64) -> Vec2 {
        Vec2::new(self.x * cos - self.y * sin, self.x * sin + self.y * cos)
    }
    /// Perpendicular (rotated +90°).
    pub fn perp(self) -> Vec2 {
        Vec2::new(-self.y, self.x)
    }
}

/// A wall piece from `a` to `b`, with its direction and normal precomputed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Segment {
    /// One end.
    pub a: Vec2,
    /// The other end.
    pub b: Vec2,
    /// Unit direction a → b.
    pub dir: Vec2,
    /// Unit normal (left of a → b).
    pub normal: Vec2,
    /// Length.
    pub len: f64,
    /// Bounding box corner with the smallest coordinates.
    pub lo: Vec2,
    /// Bounding box corner with the largest coordinates.
    pub hi: Vec2,
}

impl Segment {
    /// A segment between two points; `None` for a degenerate (zero-length or non-finite) one.
    pub fn new(a: Vec2, b: Vec2) -> Option<Segment> {
        let d = b.minus(a);
        let len = d.len();
        if !(len > 1e-9 && len.is_finite()) {
            return None;
        }
        let dir = d.scale(1.0 / len);
        Some(Segment {
            a,
            b,
            dir,
            normal: dir.perp(),
            len,
            lo: Vec2::new(a.x.min(b.x), a.y.min(b.y)),
            hi: Vec2::new(a.x.max(b.x), a.y.max(b.y)),
        })
    }

    /// Whether the segment's bounding box comes within `m` of the box `lo`..`hi` (on each
    /// axis, edges `m` apart or closer count): the cheap test before any distance.
    #[inline]
    pub fn box_near(&self, lo: Vec2, hi: Vec2, m: f64) -> bool {
        self.lo.x <= hi.x + m
            && self.hi.x >= lo.x - m
            && self.lo.y <= hi.y + m
            && self.hi.y >= lo.y - m
    }

    /// Whether `p` is within `r` of the segment (a bounding-box test first, as most walls are
    /// far from the robot).
    pub fn within(&self, p: Vec2, r: f64) -> bool {
        if p.x < self.lo.x - r || p.x > self.hi.x + r || p.y < self.lo.y - r || p.y > self.hi.y + r
        {
            return false;
        }
        let d = p.minus(self.closest(p));
        d.dot(d) <= r * r
    }

    /// The point of the segment nearest to `p`.
    pub fn closest(&self, p: Vec2) -> Vec2 {
        let t = p.minus(self.a).dot(self.dir).clamp(0.0, self.len);
        self.a.plus(self.dir.scale(t))
    }

    /// How far the segment's bounding box is from the box `lo`..`hi` along the axis that
    /// parts them most (at most any distance between the two; NaN if a coordinate is).
    pub fn box_gap(&self, lo: Vec2, hi: Vec2) -> f64 {
        let gaps = [
            self.lo.x - hi.x,
            lo.x - self.hi.x,
            self.lo.y - hi.y,
            lo.y - self.hi.y,
        ];
        if gaps.iter().any(|g| g.is_nan()) {
            return f64::NAN;
        }
        gaps.into_iter().fold(f64::NEG_INFINITY, f64::max)
    }

    /// Distance from `p` to the segment.
    pub fn distance(&self, p: Vec2) -> f64 {
        p.minus(self.closest(p)).len()
    }
}

/// Shortest distance between two segments.
pub fn segment_distance(s: &Segment, t: &Segment) -> f64 {
    if segments_cross(s, t) {
        return 0.0;
    }
    s.distance(t.a)
        .min(s.distance(t.b))
        .min(t.distance(s.a))
        .min(t.distance(s.b))
}

/// [`segment_distance`] of `s` and `t` against `r`, the four end distances worked out one at
/// a time until one is within `r`. Their `f64::min` (which skips a NaN) is one of the non-NaN
/// ones, so it is at most `r` exactly when one of them is. `Ok` with that end distance (0
/// where the two cross) when the distance is at most `r`, else `Err` with the distance.
pub fn segment_near(s: &Segment, t: &Segment, r: f64) -> Result<f64, f64> {
    if segments_cross(s, t) {
        return if 0.0 <= r { Ok(0.0) } else { Err(0.0) };
    }
    // The smallest so far, folded from the first as `segment_distance`'s chain is (so all
    // four NaN give NaN, as there).
    let mut nearest: Option<f64> = None;
    for (seg, end) in [(s, t.a), (s, t.b), (t, s.a), (t, s.b)] {
        let d = seg.distance(end);
        if d <= r {
            return Ok(d);
        }
        nearest = Some(nearest.map_or(d, |n| n.min(d)));
    }
    Err(nearest.unwrap_or(f64::NAN))
}

/// Whether [`segment_distance`] of `s` and `t` is at most `r` ([`segment_near`]).
#[cfg(test)]
fn segment_within(s: &Segment, t: &Segment, r: f64) -> bool {
    segment_near(s, t, r).is_ok()
}

fn segments_cross(s: &Segment, t: &Segment) -> bool {
    let d1 = s.dir.cross(t.a.minus(s.a));
    let d2 = s.dir.cross(t.b.minus(s.a));
    let d3 = t.dir.cross(s.a.minus(t.a));
    let d4 = t.dir.cross(s.b.minus(t.a));
    d1 * d2 < 0.0 && d3 * d4 < 0.0
}

/// How far along the ray `origin + t·dir` (unit `dir`) it hits `seg`, if it does.
pub fn ray_hit(origin: Vec2, dir: Vec2, seg: &Segment) -> Option<f64> {
    let e = seg.b.minus(seg.a);
    let denom = dir.cross(e);
    if denom.abs() < 1e-12 {
        return None; // parallel: a ray sliding along a wall returns no echo anyway
    }
    let w = seg.a.minus(origin);
    let t = w.cross(e) / denom;
    let u = w.cross(dir) / denom;
    (t >= 0.0 && (0.0..=1.0).contains(&u)).then_some(t)
}

/// Where a convex polygon overlaps a segment and how to get it out.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Overlap {
    /// The smallest translation of the polygon that separates the two.
    pub push: Vec2,
    /// The deepest point of the overlap: a polygon corner inside the wall's line, or a wall
    /// end poking into the polygon. Contact forces act here.
    pub point: Vec2,
}

/// If the convex polygon `poly` (any winding) overlaps `seg`, the smallest translation that
/// separates them and the contact point (separating-axis test). Touching is not overlapping.
pub fn polygon_segment_overlap(poly: &[Vec2], seg: &Segment) -> Option<Overlap> {
    let mut best_depth = f64::INFINITY;
    let mut best_axis = Vec2::default();
    let mut best_is_wall_normal = false;
    for i in 0..=poly.len() {
        // Axes: the segment's normal first (it separates in most near misses, so testing it
        // first is cheapest), then every polygon edge normal.
        let Some(axis) = overlap_axis(poly, seg, i) else {
            continue;
        };
        let depth = overlap_depth(poly, seg, axis);
        if depth <= 1e-9 {
            return None;
        }
        if depth < best_depth {
            best_depth = depth;
            best_axis = axis;
            best_is_wall_normal = i == 0;
        }
    }
    // Push the polygon away from the segment along the chosen axis.
    let (pmin, pmax) = project(poly, best_axis);
    let (sa, sb) = (seg.a.dot(best_axis), seg.b.dot(best_axis));
    let (smin, smax) = (sa.min(sb), sa.max(sb));
    let up = smax - pmin; // move along +axis
    let down = pmax - smin; // move along -axis
    let (push, dir) = if up < down {
        (best_axis.scale(up), best_axis)
    } else {
        (best_axis.scale(-down), best_axis.scale(-1.0))
    };
    let point = if best_is_wall_normal {
        // A polygon corner went through the wall's line: the one farthest against `dir`.
        poly.iter()
            .copied()
            .min_by(|a, b| a.dot(dir).total_cmp(&b.dot(dir)))
            .unwrap_or(seg.a)
    } else if seg.a.dot(dir) > seg.b.dot(dir) {
        seg.a
    } else {
        seg.b
    };
    Some(Overlap { push, point })
}

/// Which of [`polygon_segment_overlap`]'s axes separates `poly` from `seg` (so that it
/// returns `None`), trying axis `first` before the others in their order; `None` when none
/// does (it returns `Some`). Each axis and depth is worked out as there, so it finds a
/// separating axis exactly when `polygon_segment_overlap` does — only sooner, when `first`
/// is the one that separated the last time (a body a millisecond on is separated from a wall
/// by the same axis, and the wall normal rarely is that axis near a wall's end).
pub fn separating_axis(poly: &[Vec2], seg: &Segment, first: usize) -> Option<usize> {
    let separates =
        |i: usize| overlap_axis(poly, seg, i).is_some_and(|axis| separated_along(poly, seg, axis));
    if first <= poly.len() && separates(first) {
        return Some(first);
    }
    (0..=poly.len()).find(|&i| i != first && separates(i))
}

/// Axis `i` of the separating-axis test: 0 the segment's normal, `i` the unit normal of the
/// polygon edge ending at corner `i % n`; `None` for an edge too short to have one.
fn overlap_axis(poly: &[Vec2], seg: &Segment, i: usize) -> Option<Vec2> {
    if i == 0 {
        return Some(seg.normal);
    }
    let n = poly.len();
    let e = poly[i % n].minus(poly[i - 1]);
    let l = e.len();
    if l < 1e-12 {
        return None;
    }
    Some(e.perp().scale(1.0 / l))
}

/// Whether [`overlap_depth`] along `axis` is at most 1e-9, with the projection's ends found
/// by comparisons rather than `f64::min` and `max` (whose NaN care costs several
/// instructions a point): they pick the same projections, NaN ones skipped alike, but for
/// the sign of a zero. That sign can change only the sign of a zero difference, so not
/// whether the smaller difference is at most 1e-9.
fn separated_along(poly: &[Vec2], seg: &Segment, axis: Vec2) -> bool {
    let mut pmin = f64::INFINITY;
    let mut pmax = f64::NEG_INFINITY;
    for p in poly {
        let d = p.dot(axis);
        if d < pmin {
            pmin = d;
        }
        if d > pmax {
            pmax = d;
        }
    }
    let (sa, sb) = (seg.a.dot(axis), seg.b.dot(axis));
    let (smin, smax) = (sa.min(sb), sa.max(sb));
    (pmax - smin).min(smax - pmin) <= 1e-9
}

/// How deep `poly` and `seg` overlap along `axis` (not positive: separated).
fn overlap_depth(poly: &[Vec2], seg: &Segment, axis: Vec2) -> f64 {
    let (pmin, pmax) = project(poly, axis);
    let (sa, sb) = (seg.a.dot(axis), seg.b.dot(axis));
    let (smin, smax) = (sa.min(sb), sa.max(sb));
    (pmax - smin).min(smax - pmin)
}

fn project(poly: &[Vec2], axis: Vec2) -> (f64, f64) {
    let mut lo = f64::INFINITY;
    let mut hi = f64::NEG_INFINITY;
    for p in poly {
        let d = p.dot(axis);
        lo = lo.min(d);
        hi = hi.max(d);
    }
    (lo, hi)
}

/// Whether `p` lies inside the closed polygon `poly` (even-odd rule).
pub fn point_in_polygon(p: Vec2, poly: &[Vec2]) -> bool {
    let mut inside = false;
    let n = poly.len();
    for i in 0..n {
        let (a, b) = (poly[i], poly[(i + 1) % n]);
        if (a.y > p.y) != (b.y > p.y) {
            let x = a.x + (p.y - a.y) / (b.y - a.y) * (b.x - a.x);
            if p.x < x {
                inside = !inside;
            }
        }
    }
    inside
}

#[cfg(test)]
mod tests {
    use super::*;

    fn seg(ax: f64, ay: f64, bx: f64, by: f64) -> Segment {
        Segment::new(Vec2::new(ax, ay), Vec2::new(bx, by)).unwrap()
    }

    /// The square with corners (0, 0) and (2, 2), counter-clockwise.
    fn square2() -> [Vec2; 4] {
        [
            Vec2::new(0.0, 0.0),
            Vec2::new(2.0, 0.0),
            Vec2::new(2.0, 2.0),
            Vec2::new(0.0, 2.0),
        ]
    }

    #[test]
    fn square_overlapping_wall_is_pushed_out() {
        let sq = square2();
        let wall = seg(1.5, -5.0, 1.5, 5.0);
        let push = polygon_segment_overlap(&sq, &wall).unwrap().push;
        assert!(
            (push.x + 0.5).abs() < 1e-9 && push.y.abs() < 1e-9,
            "{push:?}"
        );
        let far = seg(3.0, -5.0, 3.0, 5.0);
        assert!(polygon_segment_overlap(&sq, &far).is_none());
    }

    #[test]
    fn ray_and_distances() {
        let wall = seg(10.0, -1.0, 10.0, 1.0);
        let t = ray_hit(Vec2::default(), Vec2::new(1.0, 0.0), &wall).unwrap();
        assert!((t - 10.0).abs() < 1e-9);
        assert!(ray_hit(Vec2::default(), Vec2::new(-1.0, 0.0), &wall).is_none());
        assert!((segment_distance(&wall, &seg(8.0, 0.0, 9.0, 0.0)) - 1.0).abs() < 1e-9);
        assert_eq!(segment_distance(&wall, &seg(9.0, 0.0, 11.0, 0.0)), 0.0);
    }

    #[test]
    fn segment_within_is_the_distance_against_a_bound() {
        let mut state = 0x2545_f491_4f6c_dd1d_u64;
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64 * 4.0 - 2.0
        };
        for _ in 0..200_000 {
            let (Some(s), Some(t)) = (
                Segment::new(Vec2::new(next(), next()), Vec2::new(next(), next())),
                Segment::new(Vec2::new(next(), next()), Vec2::new(next(), next())),
            ) else {
                continue;
            };
            let d = segment_distance(&s, &t);
            for r in [d, d - 1e-12, d + 1e-12, next().abs(), -1.0, 0.0, f64::NAN] {
                assert_eq!(segment_within(&s, &t, r), d <= r, "{s:?} {t:?} {r}");
                match segment_near(&s, &t, r) {
                    Ok(e) => assert!(e <= r && e >= d, "{s:?} {t:?} {r}"),
                    Err(e) => assert_eq!(e.to_bits(), d.to_bits(), "{s:?} {t:?} {r}"),
                }
            }
        }
    }

    #[test]
    fn point_in_square() {
        let sq = square2();
        assert!(point_in_polygon(Vec2::new(1.0, 1.0), &sq));
        assert!(!point_in_polygon(Vec2::new(3.0, 1.0), &sq));
    }
}
