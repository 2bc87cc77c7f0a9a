//! Ground paths for the body's base (the pelvis projected on the floor, with a heading): smoothed
//! waypoint polylines walked with a smooth speed profile, and arcs around a point.

use glam::Vec2;

/// Motion frames per second.
pub const FPS: f32 = 30.0;

/// Where the body stands at one frame: floor position (m) and heading (rad about +z, 0 = +x).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BasePose {
    pub xy: Vec2,
    pub yaw: f32,
}

/// Heading of a floor direction.
pub fn heading(dir: Vec2) -> f32 {
    dir.y.atan2(dir.x)
}

/// Unit floor vector of a heading.
pub fn dir(yaw: f32) -> Vec2 {
    Vec2::new(yaw.cos(), yaw.sin())
}

/// Wraps an angle into (-pi, pi].
pub fn wrap_angle(a: f32) -> f32 {
    let two_pi = std::f32::consts::TAU;
    let mut a = a % two_pi;
    if a > std::f32::consts::PI {
        a -= two_pi;
    } else if a <= -std::f32::consts::PI {
        a += two_pi;
    }
    a
}

/// Minimum-jerk easing 0 -> 1 on s in [0, 1] (zero velocity and acceleration at both ends).
pub fn min_jerk(s: f32) -> f32 {
    let s = s.clamp(0.0, 1.0);
    s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)
}

/// Corner cutting (Chaikin), keeping both end points and the direction of the end segments, so a
/// path that starts/ends along a heading keeps it.
pub fn smooth_polyline(points: &[Vec2], iterations: usize) -> Vec<Vec2> {
    let mut p = points.to_vec();
    for _ in 0..iterations {
        if p.len() < 3 {
            break;
        }
        let mut q = vec![p[0]];
        for w in p.windows(2) {
            q.push(w[0].lerp(w[1], 0.25));
            q.push(w[0].lerp(w[1], 0.75));
        }
        q[1] = p[0].lerp(p[1], 0.5);
        let n = q.len();
        q[n - 1] = p[p.len() - 2].lerp(p[p.len() - 1], 0.5);
        q.push(p[p.len() - 1]);
        p = q;
    }
    p
}

/// A polyline parameterised by arc length.
struct ArcLength {
    points: Vec<Vec2>,
    cumulative: Vec<f32>,
}

impl ArcLength {
    fn new(points: Vec<Vec2>) -> ArcLength {
        let mut cumulative = vec![0.0];
        for w in points.windows(2) {
            let last = *cumulative.last().unwrap_or(&0.0);
            cumulative.push(last + w[0].distance(w[1]));
        }
        ArcLength { points, cumulative }
    }

    fn length(&self) -> f32 {
        *self.cumulative.last().unwrap_or(&0.0)
    }

    /// Position and unit tangent at arc length `s`.
    fn at(&self, s: f32) -> (Vec2, Vec2) {
        let s = s.clamp(0.0, self.length());
        let i = self.cumulative.partition_point(|c| *c <= s).clamp(1, self.points.len() - 1);
        let (a, b) = (self.points[i - 1], self.points[i]);
        let seg = (self.cumulative[i] - self.cumulative[i - 1]).max(1e-9);
        let t = (s - self.cumulative[i - 1]) / seg;
        (a.lerp(b, t), (b - a).normalize_or(Vec2::X))
    }
}

/// Distance travelled at every frame of a walk of `length_m` at cruise speed `speed_mps` with
/// smooth (cosine) acceleration and deceleration ramps of `ramp_s` seconds. The first entry is 0,
/// the last is `length_m`.
pub fn speed_profile(length_m: f32, speed_mps: f32, ramp_s: f32) -> Vec<f32> {
    let ramp = ramp_s.min(length_m / speed_mps).max(1.0 / FPS);
    let duration = length_m / speed_mps + ramp;
    let frames = (duration * FPS).ceil().max(2.0) as usize;
    let dt = duration / (frames - 1) as f32;
    let vel = |t: f32| {
        let up = if t < ramp { 0.5 - 0.5 * (std::f32::consts::PI * t / ramp).cos() } else { 1.0 };
        let down = if t > duration - ramp { 0.5 - 0.5 * (std::f32::consts::PI * (duration - t) / ramp).cos() } else { 1.0 };
        up.min(down)
    };
    let mut s = vec![0.0];
    for k in 1..frames {
        let mid = (k as f32 - 0.5) * dt;
        s.push(s[k - 1] + vel(mid) * dt);
    }
    let total = s[frames - 1].max(1e-9);
    s.iter().map(|d| d / total * length_m).collect()
}

/// Half width (frames) of the two box filters that smooth the heading along a walk: a sharp corner
/// of angle a turns the body at no more than about a * 30 / (2 * 15 + 1) rad/s.
const HEADING_SMOOTH_RADIUS: usize = 15;

/// Base poses walking along `waypoints` at `speed_mps`; the heading follows the path tangent
/// (turned by pi when `backward`), smoothed so corners do not snap the body round. Paths that start
/// and end with straight stretches keep their end headings exactly. The first frame is at the
/// first waypoint.
pub fn walk(waypoints: &[Vec2], speed_mps: f32, backward: bool) -> Vec<BasePose> {
    let arc = ArcLength::new(smooth_polyline(waypoints, 4));
    let flip = if backward { std::f32::consts::PI } else { 0.0 };
    let samples: Vec<(Vec2, f32)> = speed_profile(arc.length(), speed_mps, 0.6)
        .into_iter()
        .map(|s| {
            let (xy, tangent) = arc.at(s);
            (xy, heading(tangent) + flip)
        })
        .collect();
    let mut unwrapped = Vec::with_capacity(samples.len());
    for (k, (_, yaw)) in samples.iter().enumerate() {
        let y = if k == 0 { *yaw } else { unwrapped[k - 1] + wrap_angle(yaw - unwrapped[k - 1]) };
        unwrapped.push(y);
    }
    let smooth = box_filter(&box_filter(&unwrapped, HEADING_SMOOTH_RADIUS), HEADING_SMOOTH_RADIUS);
    samples.iter().zip(smooth).map(|((xy, _), yaw)| BasePose { xy: *xy, yaw: wrap_angle(yaw) }).collect()
}

/// Moving average over `2 r + 1` samples; the window shrinks symmetrically at the ends, so the end
/// values are kept.
fn box_filter(x: &[f32], r: usize) -> Vec<f32> {
    (0..x.len())
        .map(|t| {
            let h = r.min(t).min(x.len() - 1 - t);
            x[t - h..=t + h].iter().sum::<f32>() / (2 * h + 1) as f32
        })
        .collect()
}

/// Base poses circling `centre` by `angle_rad` (counter-clockwise when positive) starting from
/// `start`, keeping the start's heading relative to the radius, at `speed_mps` along the arc.
pub fn arc_around(centre: Vec2, start: BasePose, angle_rad: f32, speed_mps: f32) -> Vec<BasePose> {
    let radius = (start.xy - centre).length();
    let length = radius * angle_rad.abs();
    speed_profile(length.max(1e-3), speed_mps, 0.5)
        .into_iter()
        .map(|s| {
            let a = angle_rad.signum() * s / radius.max(1e-6);
            let rot = glam::Mat2::from_angle(a);
            BasePose { xy: centre + rot * (start.xy - centre), yaw: wrap_angle(start.yaw + a) }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn speed_profile_reaches_length_with_bounded_speed() {
        let s = speed_profile(3.0, 0.8, 0.6);
        assert_eq!(s[0], 0.0);
        assert!((s.last().copied().unwrap_or(0.0) - 3.0).abs() < 1e-5);
        let vmax = s.windows(2).map(|w| (w[1] - w[0]) * FPS).fold(0.0, f32::max);
        assert!(vmax <= 0.8 * 1.02 && vmax > 0.75, "{vmax}");
        assert!((s[1] - s[0]) * FPS < 0.1, "starts slowly");
    }

    #[test]
    fn smoothing_keeps_ends_and_end_directions() {
        let pts = [Vec2::ZERO, Vec2::new(1.0, 0.0), Vec2::new(1.0, 1.0)];
        let q = smooth_polyline(&pts, 3);
        assert_eq!(q[0], pts[0]);
        assert_eq!(*q.last().expect("points"), pts[2]);
        assert!((q[1] - q[0]).normalize().abs_diff_eq(Vec2::X, 1e-6));
        let n = q.len();
        assert!((q[n - 1] - q[n - 2]).normalize().abs_diff_eq(Vec2::Y, 1e-6));
    }

    #[test]
    fn walking_headings_follow_the_path() {
        let poses = walk(&[Vec2::ZERO, Vec2::new(2.0, 0.0)], 1.0, false);
        assert!(poses.iter().all(|p| p.yaw.abs() < 1e-5));
        let corner = walk(&[Vec2::ZERO, Vec2::new(1.0, 0.0), Vec2::new(1.0, 1.5)], 0.8, false);
        let rate = corner.windows(2).map(|w| wrap_angle(w[1].yaw - w[0].yaw).abs() * FPS).fold(0.0, f32::max);
        assert!(rate < 2.0, "turn rate {rate} rad/s");
        let end = corner.last().expect("poses").yaw;
        assert!((end - std::f32::consts::FRAC_PI_2).abs() < 1e-4, "end heading kept: {end}");
        let back = walk(&[Vec2::ZERO, Vec2::new(2.0, 0.0)], 1.0, true);
        assert!((back[3].yaw.abs() - std::f32::consts::PI).abs() < 1e-5);
        let arc = arc_around(Vec2::ZERO, BasePose { xy: Vec2::new(-1.0, 0.0), yaw: 0.0 }, 1.0, 0.5);
        let last = arc.last().expect("poses");
        assert!((last.xy.length() - 1.0).abs() < 1e-5 && (last.yaw - 1.0).abs() < 1e-5);
        assert!((wrap_angle(3.0 * std::f32::consts::PI) - std::f32::consts::PI).abs() < 1e-5);
    }
}
