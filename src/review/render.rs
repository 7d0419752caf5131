//! A small z-buffer renderer for eye previews.
//!
//! Each eye is rendered through its own pinhole camera exactly as the rest of
//! the tool sees it ([`crate::rig::EyeCamera`]): eye space looks down -Z, at
//! depth `s` the image window spans `x ∈ [(o − hAp/2) s/f, (o + hAp/2) s/f]`
//! ([`PinholeCamera::slopes`]), and geometry is clipped to the eye's
//! clipping range. Pixel `(i, j)` samples the ray through its centre
//! `(i + ½, j + ½)`; a triangle covers a pixel when that centre is inside it
//! (top-left fill rule, so shared edges are drawn once). Depth is tested on
//! `1/s`, which is affine in screen space, so it is exact per pixel.
//!
//! Cost: each row of a triangle is walked only across the pixels it covers
//! (found with the same exact test, see `Target::triangle`), and a covered
//! run is drawn in two vectorised passes (`RowSpan::fill`: its depths, then
//! a branch-free depth test; 4 lanes wide with AVX2 where the CPU has it,
//! the same bits at any width). A draw projects its triangles first and
//! rasterises them one band of rows at a time (`BAND_BYTES` of buffers,
//! which stay in the cache), every band in placement order, so each pixel
//! sees what an unbanded draw gives it. The flat colour is converted to
//! sRGB once per triangle; each thread reuses its z-buffers
//! (`with_target`); pictures are box-filtered straight from the buffers;
//! [`render_pair_stages`] gives the pictures after several prefixes of the
//! placements from one z-buffer (review's "before" and "after" thumbnails:
//! the floating windows are the last placements), repainting only what the
//! later placements drew over: the same pictures separate renders give.
//! The eyes render in parallel (rayon), and callers run frames in
//! parallel.
//!
//! Shading is deliberately simple: each mesh's review colour (displayColor,
//! else its material's diffuse, else grey) times a headlight term
//! `ambient + (1 − ambient)·|n·v|`, flat per triangle. The floating-window
//! masks are black geometry and so render black wherever they are in front.
//!
//! When the image aspect differs from the aperture's (a RenderSettings
//! resolution), the aperture is expanded to fit, as USD's default
//! `expandAperture` conform policy does.

use glam::{DAffine3, DVec3};

use super::{Image, Resolution};
use crate::frustum::Side;
use crate::rig::{EyeCamera, StereoRig};
use crate::scene::Scene;

/// The headlight's ambient share.
pub const AMBIENT: f64 = 0.28;
/// The sky behind everything: top and horizon colours (sRGB).
pub const SKY_TOP: [u8; 3] = [152, 176, 204];
pub const SKY_BOTTOM: [u8; 3] = [214, 222, 230];

/// One eye as a projection onto a pixel grid.
#[derive(Clone, Copy, Debug)]
pub struct EyeView {
    /// World → eye space.
    pub world_to_eye: DAffine3,
    /// Rig space → eye space.
    pub rig_to_eye: DAffine3,
    /// Eye space → rig space.
    pub eye_to_rig: DAffine3,
    /// Window slopes `x/s` (left, right) and `y/s` (bottom, top), after the
    /// aspect conform.
    pub slopes: [f64; 4],
    pub near: f64,
    pub far: f64,
    pub width: u32,
    pub height: u32,
}

impl EyeView {
    pub fn new(rig: &StereoRig, side: Side, res: &Resolution) -> EyeView {
        let eye: &EyeCamera = match side {
            Side::Left => &rig.left,
            Side::Right => &rig.right,
        };
        let [mut l, mut r, mut b, mut t] = eye.camera.slopes();
        let image_aspect = res.width as f64 * res.pixel_aspect / res.height as f64;
        let window_aspect = (r - l) / (t - b);
        if image_aspect > window_aspect * (1.0 + 1e-9) {
            let (c, half) = (0.5 * (l + r), 0.5 * (t - b) * image_aspect);
            l = c - half;
            r = c + half;
        } else if image_aspect < window_aspect * (1.0 - 1e-9) {
            let (c, half) = (0.5 * (b + t), 0.5 * (r - l) / image_aspect);
            b = c - half;
            t = c + half;
        }
        let eye_to_world = rig.rig_to_world * eye.eye_to_rig;
        EyeView {
            world_to_eye: eye_to_world.inverse(),
            rig_to_eye: eye.eye_to_rig.inverse(),
            eye_to_rig: eye.eye_to_rig,
            slopes: [l, r, b, t],
            near: eye.camera.near,
            far: eye.camera.far,
            width: res.width,
            height: res.height,
        }
    }

    /// Pixel coordinates (x right, y down; pixel centres at half-integers)
    /// and depth `s` of an eye-space point in front of the eye.
    #[inline]
    pub fn project_eye(&self, p: DVec3) -> (f64, f64, f64) {
        let s = -p.z;
        let [l, r, b, t] = self.slopes;
        let x = (p.x / s - l) / (r - l) * self.width as f64;
        let y = (t - p.y / s) / (t - b) * self.height as f64;
        (x, y, s)
    }

    /// [`EyeView::project_eye`] of a rig-space point.
    pub fn project_rig(&self, p: DVec3) -> (f64, f64, f64) {
        self.project_eye(self.rig_to_eye.transform_point3(p))
    }

    /// [`EyeView::project_eye`] of a world-space point.
    pub fn project_world(&self, p: DVec3) -> (f64, f64, f64) {
        self.project_eye(self.world_to_eye.transform_point3(p))
    }

    /// The rig depth of the point seen at pixel centre `(i, j)` at eye depth `s`.
    pub fn rig_depth_at(&self, i: u32, j: u32, s: f64) -> f64 {
        self.rig_depth_on_ray(self.column_slope(i), self.row_slope(j), s)
    }

    /// The slope `x/s` of the rays through column `i`'s pixel centres.
    fn column_slope(&self, i: u32) -> f64 {
        let [l, r, _, _] = self.slopes;
        l + (i as f64 + 0.5) / self.width as f64 * (r - l)
    }

    /// The slope `y/s` of the rays through row `j`'s pixel centres.
    fn row_slope(&self, j: u32) -> f64 {
        let [_, _, b, t] = self.slopes;
        t - (j as f64 + 0.5) / self.height as f64 * (t - b)
    }

    /// The rig depth of the point at eye depth `s` on the ray of slopes
    /// `(xs, ys)`.
    fn rig_depth_on_ray(&self, xs: f64, ys: f64, s: f64) -> f64 {
        -self.eye_to_rig.transform_point3(DVec3::new(xs * s, ys * s, -s)).z
    }
}

/// What to draw.
pub struct RenderInput<'a> {
    pub scene: &'a Scene,
    /// Review colour per mesh (linear RGB).
    pub colors: &'a [[f32; 3]],
    /// Placements not drawn (e.g. the masks, for a "before" picture).
    pub hidden: &'a [bool],
}

/// A rendered eye: the picture and, per pixel, the rig depth of what is seen
/// there (`f32::INFINITY` where only sky is).
pub struct Rendered {
    pub image: Image,
    pub depth: Vec<f32>,
}

impl Rendered {
    /// The nearest and farthest rig depth of any geometry seen.
    pub fn depth_range(&self) -> Option<(f64, f64)> {
        let mut lo = f32::INFINITY;
        let mut hi = f32::NEG_INFINITY;
        for &d in &self.depth {
            if d.is_finite() {
                lo = lo.min(d);
                hi = hi.max(d);
            }
        }
        lo.is_finite().then_some((lo as f64, hi as f64))
    }
}

fn srgb(v: f64) -> u8 {
    let v = v.clamp(0.0, 1.0);
    let s = if v <= 0.0031308 { 12.92 * v } else { 1.055 * v.powf(1.0 / 2.4) - 0.055 };
    (s * 255.0 + 0.5) as u8
}

/// Clips a polygon in eye space to `near <= s <= far`.
fn clip_depth(poly: &[DVec3], near: f64, far: f64, out: &mut Vec<DVec3>, tmp: &mut Vec<DVec3>) {
    // s = -z; inside(near): s >= near; inside(far): s <= far.
    tmp.clear();
    clip_one(poly, |p| -p.z - near, tmp);
    out.clear();
    clip_one(tmp, |p| far + p.z, out);
}

fn clip_one(poly: &[DVec3], f: impl Fn(DVec3) -> f64, out: &mut Vec<DVec3>) {
    let n = poly.len();
    for i in 0..n {
        let (a, b) = (poly[i], poly[(i + 1) % n]);
        let (fa, fb) = (f(a), f(b));
        if fa >= 0.0 {
            out.push(a);
        }
        if (fa >= 0.0) != (fb >= 0.0) {
            out.push(a + (b - a) * (fa / (fa - fb)));
        }
    }
}

/// One covered run of a row: its edges `e_k = a_k·x + by_k + c_k` (`by_k`
/// = `b_k·y` of the row), the vertices' `1/s`, twice the area and the
/// colour (with [`DRAWN`]).
struct RowSpan {
    /// `[a_k, c_k]`.
    edges: [[f64; 2]; 3],
    by: [f64; 3],
    w: [f64; 3],
    area: f64,
    color: u64,
}

impl RowSpan {
    /// Draws the run at pixel centres `centers` into `depth` and `colors`
    /// (the run's pixels), with `run` as scratch. The same `e` and depth
    /// as the coverage test computes, without the test, in two passes the
    /// compiler vectorises: the run's `1/s` (the same operations in the
    /// same order as the test, at the same pixel centres), then the depth
    /// test. On x86-64 with AVX2 the same code runs 4 lanes wide: IEEE
    /// operations give the same bits at any width (no fused multiply-add
    /// is enabled), so the pictures are the same.
    fn fill(&self, centers: &[f64], run: &mut Vec<f64>, depth: &mut [f64], colors: &mut [u64]) {
        #[cfg(target_arch = "x86_64")]
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2 (checked just above).
            return unsafe { self.fill_avx2(centers, run, depth, colors) };
        }
        self.fill_portable(centers, run, depth, colors)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn fill_avx2(&self, centers: &[f64], run: &mut Vec<f64>, depth: &mut [f64], colors: &mut [u64]) {
        self.fill_portable(centers, run, depth, colors)
    }

    #[inline(always)]
    fn fill_portable(&self, centers: &[f64], run: &mut Vec<f64>, depth: &mut [f64], colors: &mut [u64]) {
        let RowSpan { edges: [e0, e1, e2], by, w, area, color } = *self;
        run.clear();
        run.extend(centers.iter().map(|&px| {
            let v0 = e0[0] * px + by[0] + e0[1];
            let v1 = e1[0] * px + by[1] + e1[1];
            let v2 = e2[0] * px + by[2] + e2[1];
            (v0 * w[0] + v1 * w[1] + v2 * w[2]) / area
        }));
        // Branch-free selects (whether the nearer wins is data, not
        // control): `inv > depth` as an all-ones 64-bit mask picks both the
        // depth's and the colour's bits; a tie keeps what is stored, as the
        // strict test does (never NaN: the triangle's area test rules out
        // non-finite vertices).
        for ((depth, rgb), &inv) in depth.iter_mut().zip(colors.iter_mut()).zip(run.iter()) {
            let nearer = ((inv > *depth) as u64).wrapping_neg();
            *rgb = (color & nearer) | (*rgb & !nearer);
            *depth = f64::from_bits((inv.to_bits() & nearer) | (depth.to_bits() & !nearer));
        }
    }
}

/// The z-buffer of one eye: inverse eye depth and the shaded sRGB colour per
/// pixel (each triangle's flat colour is converted to sRGB once).
///
/// Targets are reused: [`with_target`] keeps each thread's last ones, so a
/// render clears buffers it already owns instead of faulting in new pages.
struct Target {
    width: u32,
    height: u32,
    inv_depth: Vec<f64>,
    /// `0x00RRGGBB` with [`DRAWN`] set where anything was drawn (0 where
    /// not), one per 64-bit lane so that the depth test's select is the
    /// same width as the depth's (the compiler vectorises both).
    color: Vec<u64>,
    /// Column `x`'s pixel centre `x + 0.5`.
    centers: Vec<f64>,
    /// One row run's `1/s`, reused from row to row.
    run: Vec<f64>,
    /// The pixels drawn over since the last [`Target::take_dirty`]: columns
    /// and rows, inclusive (`None`: none).
    dirty: Option<[usize; 4]>,
    /// The screen-space triangles of one [`Target::draw`], in order, with
    /// their colours, reused from draw to draw.
    queue: Vec<([(f64, f64, f64); 3], u32)>,
    /// Rows per band ([`BAND_BYTES`] of buffers).
    band_rows: i64,
}

/// The bit of [`Target`]'s colours that says a pixel was drawn: exactly
/// where its `1/s` is above 0 (a write needs `1/s` above the stored value,
/// which starts at 0), so a picture reads the colours alone.
const DRAWN: u64 = 1 << 32;

/// How many bytes of the depth and colour buffers (16 per pixel) one band
/// of rows holds: small enough to stay in a core's cache while every
/// triangle crossing it is drawn.
const BAND_BYTES: usize = 256 * 1024;

thread_local! {
    /// Each thread's idle targets (at most a few: one per nesting level of
    /// the renders running on the thread).
    static IDLE_TARGETS: std::cell::RefCell<Vec<Target>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// Runs `f` on a cleared target of `width` × `height`, one of this thread's
/// idle targets when there is one.
fn with_target<R>(width: u32, height: u32, f: impl FnOnce(&mut Target) -> R) -> R {
    let mut target = IDLE_TARGETS.with(|idle| idle.borrow_mut().pop()).unwrap_or_else(Target::empty);
    target.reset(width, height);
    let result = f(&mut target);
    IDLE_TARGETS.with(|idle| idle.borrow_mut().push(target));
    result
}

/// One edge of a screen-space triangle as `e(p) = a·x + b·y + c`, positive
/// inside; `top_left` says whether a pixel centre exactly on it is inside.
#[derive(Clone, Copy)]
struct Edge {
    a: f64,
    b: f64,
    c: f64,
    top_left: bool,
}

impl Target {
    fn empty() -> Target {
        Target { width: 0, height: 0, inv_depth: vec![], color: vec![], centers: vec![], run: vec![], dirty: None, queue: vec![], band_rows: 1 }
    }

    /// Nothing drawn, at `width` × `height`.
    fn reset(&mut self, width: u32, height: u32) {
        let n = width as usize * height as usize;
        self.inv_depth.clear();
        self.inv_depth.resize(n, 0.0);
        self.color.clear();
        self.color.resize(n, 0);
        if self.width != width {
            self.centers.clear();
            self.centers.extend((0..width).map(|x| x as f64 + 0.5));
        }
        (self.width, self.height, self.dirty) = (width, height, None);
        self.band_rows = (BAND_BYTES / (16 * width.max(1) as usize)).max(1) as i64;
    }

    /// The pixels drawn over since the last call (columns and rows,
    /// inclusive), and none from now on.
    fn take_dirty(&mut self) -> Option<[usize; 4]> {
        self.dirty.take()
    }

    /// Rasterises one screen-space triangle (x, y, 1/s) with a flat colour.
    ///
    /// Each row of the bounding box is walked only across the pixels the
    /// triangle covers: each edge's `e`, evaluated in floating point, is
    /// monotone along a row (a product and two sums, each monotone in x), so
    /// the covered pixels of a row are one run. The walk starts at the
    /// analytic left end of that run and steps from there with the exact
    /// per-pixel test, so the guess only decides how far it walks, never
    /// which pixels are covered.
    fn triangle(&mut self, v: [(f64, f64, f64); 3], color: u32, rows: (i64, i64)) {
        let area = (v[1].0 - v[0].0) * (v[2].1 - v[0].1) - (v[1].1 - v[0].1) * (v[2].0 - v[0].0);
        if !(area.abs() > 1e-12) || !area.is_finite() {
            return;
        }
        // Orient counter-clockwise in (x right, y down) terms: area > 0.
        let v = if area < 0.0 { [v[0], v[2], v[1]] } else { v };
        let area = area.abs();
        let min_x = v.iter().map(|p| p.0).fold(f64::INFINITY, f64::min);
        let max_x = v.iter().map(|p| p.0).fold(f64::NEG_INFINITY, f64::max);
        let min_y = v.iter().map(|p| p.1).fold(f64::INFINITY, f64::min);
        let max_y = v.iter().map(|p| p.1).fold(f64::NEG_INFINITY, f64::max);
        let x0 = ((min_x - 0.5).ceil().max(0.0)) as i64;
        let x1 = ((max_x - 0.5).floor().min(self.width as f64 - 1.0)) as i64;
        let y0 = ((min_y - 0.5).ceil().max(0.0)) as i64;
        let y1 = ((max_y - 0.5).floor().min(self.height as f64 - 1.0)) as i64;
        // Only the rows of the band being drawn (each row is drawn the same
        // whichever band draws it).
        let (y0, y1) = (y0.max(rows.0), y1.min(rows.1));
        if x0 > x1 || y0 > y1 {
            return;
        }
        // Edge k is the one opposite vertex k: e_k(p) = cross(b − a, p − a)
        // for the edge a → b; with this winding it is positive inside and
        // e_0 + e_1 + e_2 = area.
        let edge = |p: (f64, f64, f64), q: (f64, f64, f64)| {
            let (a, b) = (-(q.1 - p.1), q.0 - p.0);
            let c = -(a * p.0 + b * p.1);
            // Top-left rule (y down, this winding): a top edge is horizontal
            // running in +x, a left edge runs upward (dy < 0); a pixel centre
            // exactly on an edge belongs to the triangle only for those.
            let top_left = (q.1 - p.1) < 0.0 || ((q.1 - p.1) == 0.0 && (q.0 - p.0) > 0.0);
            Edge { a, b, c, top_left }
        };
        let edges = [edge(v[1], v[2]), edge(v[2], v[0]), edge(v[0], v[1])];
        let w = [v[0].2, v[1].2, v[2].2];
        let inv_a = edges.map(|e| 1.0 / e.a);
        let width = self.width as usize;
        for y in y0..=y1 {
            let py = y as f64 + 0.5;
            let by = edges.map(|e| e.b * py);
            // The edges the pixel at x fails (bit k for edge k). `e` is
            // evaluated as a·x + b·y + c, left to right, with b·y shared by
            // the row.
            let test = |x: i64| -> u8 {
                let px = x as f64 + 0.5;
                let mut fails = 0u8;
                for (k, e) in edges.iter().enumerate() {
                    let value = e.a * px + by[k] + e.c;
                    if value < 0.0 || (value == 0.0 && !e.top_left) {
                        fails |= 1 << k;
                    }
                }
                fails
            };
            // Failing edges that stepping right (a > 0) or left (a < 0) can
            // cure; any other failing edge fails on the rest of the row too.
            // `lo`, `hi`: where the run starts and ends, analytically (only
            // a guess of where to start walking).
            let (mut cured_rightwards, mut cured_leftwards) = (0u8, 0u8);
            let (mut lo, mut hi) = (f64::NEG_INFINITY, f64::INFINITY);
            for (k, e) in edges.iter().enumerate() {
                let at = -(by[k] + e.c) * inv_a[k];
                if e.a > 0.0 {
                    cured_rightwards |= 1 << k;
                    lo = lo.max(at);
                } else if e.a < 0.0 {
                    cured_leftwards |= 1 << k;
                    hi = hi.min(at);
                }
            }
            // The pixel whose centre is nearest `at` (truncation is that
            // pixel's floor for the positive `at` that matter; any other
            // lands on the clamp).
            let near_pixel = |at: f64, fallback: i64| if at.is_finite() { (at as i64).clamp(x0, x1) } else { fallback };
            // A covered pixel of the row, if any: from the guess, step the
            // one way that can cure every edge failing there.
            let guess = near_pixel(lo, x0);
            let mut fails = test(guess);
            let (step, curable) = if fails & !cured_rightwards == 0 { (1, cured_rightwards) } else { (-1, cured_leftwards) };
            let mut x = guess;
            while fails != 0 && fails & !curable == 0 && (x0..=x1).contains(&(x + step)) {
                x += step;
                fails = test(x);
            }
            if fails != 0 {
                continue;
            }
            // The run's ends: from the seed leftwards, and from the guess
            // of the right end towards the seed or away from it.
            let seed = x;
            let mut start = seed;
            while start > x0 && test(start - 1) == 0 {
                start -= 1;
            }
            let mut end = near_pixel(hi, x1).max(seed);
            if test(end) == 0 {
                while end < x1 && test(end + 1) == 0 {
                    end += 1;
                }
            } else {
                while test(end - 1) != 0 {
                    end -= 1;
                }
                end -= 1;
            }
            // Every pixel of the run is covered: drawn without the test
            // (`RowSpan::fill`).
            let row = y as usize * width;
            let range = row + start as usize..row + end as usize + 1;
            let Target { inv_depth, color: colors, centers, run, dirty, .. } = self;
            let (x_start, x_end, row_y) = (start as usize, end as usize, y as usize);
            *dirty = Some(match *dirty {
                None => [x_start, x_end, row_y, row_y],
                Some([a, b, c, d]) => [a.min(x_start), b.max(x_end), c.min(row_y), d.max(row_y)],
            });
            let span = RowSpan { edges: edges.map(|e| [e.a, e.c]), by, w, area, color: color as u64 | DRAWN };
            span.fill(&centers[start as usize..end as usize + 1], run, &mut inv_depth[range.clone()], &mut colors[range]);
        }
    }

    /// Draws the placements `range` of the input on `frame` (hidden and
    /// invisible ones skipped), in placement order.
    fn draw(&mut self, input: &RenderInput, frame: usize, view: &EyeView, range: std::ops::Range<usize>) {
        let scene = input.scene;
        let [l, r, b, t] = view.slopes;
        // Side planes of the eye frustum in eye space, for a quick reject.
        let outside = |p: &DVec3| -> u8 {
            let s = -p.z;
            ((p.x < l * s) as u8) | (((p.x > r * s) as u8) << 1) | (((p.y < b * s) as u8) << 2) | (((p.y > t * s) as u8) << 3)
        };
        let mut eye_pts: Vec<DVec3> = Vec::new();
        let (mut poly, mut tmp) = (Vec::with_capacity(8), Vec::with_capacity(8));
        let mut proj: Vec<(f64, f64, f64)> = Vec::with_capacity(8);
        let mut queue = std::mem::take(&mut self.queue);
        queue.clear();
        for pi in range {
            let p = &scene.placements[pi];
            if input.hidden.get(pi).copied().unwrap_or(false) || !p.visible(frame) {
                continue;
            }
            let mesh = &scene.meshes[p.mesh as usize];
            let to_eye = view.world_to_eye * *p.local_to_world.at(frame);
            let base = input.colors.get(p.mesh as usize).copied().unwrap_or([0.6; 3]);
            eye_pts.clear();
            eye_pts.extend(mesh.points.at(frame).iter().map(|q| to_eye.transform_point3(q.as_dvec3())));
            for tri in &mesh.triangles {
                let [a, bb, c] = tri.map(|i| eye_pts[i as usize]);
                let sa = -a.z;
                let (sb, sc) = (-bb.z, -c.z);
                if (sa < view.near && sb < view.near && sc < view.near) || (sa > view.far && sb > view.far && sc > view.far) {
                    continue;
                }
                if sa > 0.0 && sb > 0.0 && sc > 0.0 && (outside(&a) & outside(&bb) & outside(&c)) != 0 {
                    continue;
                }
                let normal = (bb - a).cross(c - a);
                let len = normal.length();
                if !(len > 0.0) {
                    continue;
                }
                let centroid = (a + bb + c) / 3.0;
                let facing = (normal / len).dot(-centroid.normalize_or_zero()).abs();
                let shade = (AMBIENT + (1.0 - AMBIENT) * facing) as f32;
                let [red, green, blue] = base.map(|k| srgb((k * shade) as f64) as u32);
                let color = red << 16 | green << 8 | blue;
                clip_depth(&[a, bb, c], view.near, view.far, &mut poly, &mut tmp);
                if poly.len() < 3 {
                    continue;
                }
                proj.clear();
                proj.extend(poly.iter().map(|q| {
                    let (x, y, s) = view.project_eye(*q);
                    (x, y, 1.0 / s)
                }));
                for k in 1..proj.len() - 1 {
                    queue.push(([proj[0], proj[k], proj[k + 1]], color));
                }
            }
        }
        // Band by band, every triangle in placement order: each band's
        // buffers stay in the cache while its triangles are drawn, and each
        // pixel sees the same triangles in the same order as without bands.
        let band = self.band_rows;
        let mut top = 0i64;
        while top < self.height as i64 {
            let bottom = (top + band - 1).min(self.height as i64 - 1);
            for &(v, color) in &queue {
                let (lo, hi) = v.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| (lo.min(p.1), hi.max(p.1)));
                if hi >= top as f64 && lo <= bottom as f64 + 1.0 {
                    self.triangle(v, color, (top, bottom));
                }
            }
            top = bottom + 1;
        }
        self.queue = queue;
    }

    /// The picture: the drawn colour where anything was drawn, else the
    /// sky's vertical gradient.
    fn image(&self) -> Image {
        self.picture(1)
    }

    /// [`Target::image`]`.downsample(factor)`, made from the buffers without
    /// the full-size picture in between.
    fn picture(&self, factor: u32) -> Image {
        let mut out = Image::new(self.width / factor, self.height / factor, [0; 3]);
        let all = [0, self.width as usize - 1, 0, self.height as usize - 1];
        self.paint(&mut out, factor, all);
        out
    }

    /// Repaints the pixels of `out` (a [`Target::picture`] of `factor`)
    /// that cover the full-size pixels `[x0, x1, y0, y1]` (inclusive):
    /// each is the rounded box mean of its `factor`² full-size pixels, as
    /// [`Image::downsample`] averages them.
    fn paint(&self, out: &mut Image, factor: u32, [x0, x1, y0, y1]: [usize; 4]) {
        let (w, h, f) = (self.width as usize, self.height, factor as usize);
        let (cols, rows) = (x0 / f..(x1 / f + 1).min(out.width as usize), y0 / f..(y1 / f + 1).min(out.height as usize));
        let skies: Vec<[u8; 3]> = (rows.start * f..rows.end * f)
            .map(|y| {
                let t = y as f64 / (h.max(2) - 1) as f64;
                [0, 1, 2].map(|k| (SKY_TOP[k] as f64 * (1.0 - t) + SKY_BOTTOM[k] as f64 * t).round() as u8)
            })
            .collect();
        for y in rows.clone() {
            let out_row = &mut out.rgb[3 * y * out.width as usize..3 * (y + 1) * out.width as usize];
            for x in cols.clone() {
                let mut acc = [0u32; 3];
                for dy in 0..f {
                    let (fy, sky) = (y * f + dy, skies[(y - rows.start) * f + dy]);
                    let sky = (sky[0] as u64) << 16 | (sky[1] as u64) << 8 | sky[2] as u64;
                    for &c in &self.color[fy * w + x * f..fy * w + x * f + f] {
                        let rgb = if c & DRAWN != 0 { c } else { sky };
                        acc[0] += (rgb >> 16) as u32 & 0xff;
                        acc[1] += (rgb >> 8) as u32 & 0xff;
                        acc[2] += rgb as u32 & 0xff;
                    }
                }
                out_row[3 * x..3 * x + 3].copy_from_slice(&super::box_mean(acc, factor * factor));
            }
        }
    }

    /// Per pixel, the rig depth of what is seen there (`f32::INFINITY` for
    /// sky).
    fn depth(&self, view: &EyeView) -> Vec<f32> {
        let w = self.width as usize;
        let columns: Vec<f64> = (0..self.width).map(|i| view.column_slope(i)).collect();
        let mut out = Vec::with_capacity(self.inv_depth.len());
        for (j, row) in self.inv_depth.chunks_exact(w.max(1)).enumerate() {
            let ys = view.row_slope(j as u32);
            out.extend(row.iter().zip(&columns).map(|(&inv, &xs)| if inv > 0.0 { view.rig_depth_on_ray(xs, ys, 1.0 / inv) as f32 } else { f32::INFINITY }));
        }
        out
    }
}

/// Renders one eye on one frame.
pub fn render_eye(input: &RenderInput, frame: usize, view: &EyeView) -> Rendered {
    with_target(view.width, view.height, |target| {
        target.draw(input, frame, view, 0..input.scene.placements.len());
        Rendered { image: target.image(), depth: target.depth(view) }
    })
}

/// One eye's pictures after drawing the placements `0..stages[k]`, for each
/// `k` (`stages` ascending), each box-filtered `factor` times smaller
/// ([`Image::downsample`]): the same pictures separate renders of those
/// placements give, from one z-buffer drawn once. Each picture after the
/// first is the one before it with only the pixels drawn over since
/// repainted.
pub fn render_eye_stages(input: &RenderInput, frame: usize, view: &EyeView, stages: &[usize], factor: u32) -> Vec<Image> {
    let factor = factor.max(1);
    with_target(view.width, view.height, |target| {
        let mut drawn = 0;
        let mut pictures: Vec<Image> = Vec::with_capacity(stages.len());
        for &end in stages {
            let end = end.min(input.scene.placements.len()).max(drawn);
            target.draw(input, frame, view, drawn..end);
            drawn = end;
            let dirty = target.take_dirty();
            let picture = match (pictures.last(), dirty) {
                (None, _) => target.picture(factor),
                (Some(before), None) => before.clone(),
                (Some(before), Some(rect)) => {
                    let mut picture = before.clone();
                    target.paint(&mut picture, factor, rect);
                    picture
                }
            };
            pictures.push(picture);
        }
        pictures
    })
}

/// Both eyes of one frame, rendered in parallel, with `supersample`² samples
/// per pixel (1: one sample at each pixel centre, exact).
pub fn render_pair(input: &RenderInput, frame: usize, rig: &StereoRig, res: &Resolution, supersample: u32) -> (Rendered, Rendered) {
    let big = res.scaled(supersample.max(1));
    let one = |side: Side| {
        let r = render_eye(input, frame, &EyeView::new(rig, side, &big));
        if supersample <= 1 {
            r
        } else {
            // Depth stays at pixel centres of the fine grid's first sample.
            let f = supersample as usize;
            let (w, h) = (res.width as usize, res.height as usize);
            let mut depth = vec![f32::INFINITY; w * h];
            for y in 0..h {
                for x in 0..w {
                    let mut d = f32::INFINITY;
                    for dy in 0..f {
                        for dx in 0..f {
                            d = d.min(r.depth[(y * f + dy) * big.width as usize + x * f + dx]);
                        }
                    }
                    depth[y * w + x] = d;
                }
            }
            Rendered { image: r.image.downsample(supersample), depth }
        }
    };
    let (left, right) = rayon::join(|| one(Side::Left), || one(Side::Right));
    (left, right)
}

/// Both eyes' pictures of one frame (left, right) at each of `stages`, as
/// [`render_eye_stages`], the eyes in parallel, with `supersample`² samples
/// per pixel. No depth: for pictures only (thumbnails, previews).
pub fn render_pair_stages(input: &RenderInput, frame: usize, rig: &StereoRig, res: &Resolution, supersample: u32, stages: &[usize]) -> Vec<(Image, Image)> {
    let big = res.scaled(supersample.max(1));
    let one = |side: Side| -> Vec<Image> { render_eye_stages(input, frame, &EyeView::new(rig, side, &big), stages, supersample) };
    let (left, right) = rayon::join(|| one(Side::Left), || one(Side::Right));
    left.into_iter().zip(right).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frustum::PinholeCamera;
    use crate::scene::*;
    use glam::Vec3;

    fn rig() -> StereoRig {
        crate::rig::test_rig(
            PinholeCamera::centred(36.0, 36.0, 18.0, 0.1, 100.0),
            0.2,
            10.0,
        )
    }

    fn quad_scene(corners: [Vec3; 4]) -> Scene {
        let mesh = Mesh::from_polygons("/q".into(), Track::Static(corners.to_vec()), &[4], &[0, 1, 2, 3], &[], false).unwrap();
        test_scene(mesh, vec![DAffine3::IDENTITY])
    }

    #[test]
    fn a_quad_covers_exactly_the_pixel_centres_inside_it() {
        // At depth 10 (the screen plane) the left eye's window spans x in
        // [-5, 5] around the rig centre, y in [-2.5, 2.5]; 100 x 50 pixels
        // of 0.1. A quad x in [-5, -2.02] covers columns whose centres
        // -5 + 0.1 (i + 0.5) < -2.02: i <= 29.
        let res = Resolution { width: 100, height: 50, pixel_aspect: 1.0 };
        let z = -10.0;
        let scene = quad_scene([Vec3::new(-6.0, -3.0, z), Vec3::new(-2.02, -3.0, z), Vec3::new(-2.02, 3.0, z), Vec3::new(-6.0, 3.0, z)]);
        let colors = [[0.0f32; 3]];
        let input = RenderInput { scene: &scene, colors: &colors, hidden: &[] };
        let r = rig();
        for side in Side::BOTH {
            let out = render_eye(&input, 0, &EyeView::new(&r, side, &res));
            for y in 0..50 {
                for x in 0..100 {
                    assert_eq!(out.image.get(x, y) == [0, 0, 0], x <= 29, "{side:?} pixel {x},{y}");
                }
            }
            assert!((out.depth[0] - 10.0).abs() < 1e-4);
        }
    }

    /// Two quads: a red one filling the view at depth 20, a blue one at
    /// depth 5 covering its middle.
    fn two_quads() -> (Scene, [[f32; 3]; 2]) {
        let far = [Vec3::new(-50.0, -50.0, -20.0), Vec3::new(50.0, -50.0, -20.0), Vec3::new(50.0, 50.0, -20.0), Vec3::new(-50.0, 50.0, -20.0)];
        let mut scene = quad_scene(far);
        let near = Mesh::from_polygons("/n".into(), Track::Static(far.iter().map(|p| Vec3::new(p.x * 0.01, p.y * 0.01, -5.0)).collect()), &[4], &[0, 1, 2, 3], &[], false).unwrap();
        scene.meshes.push(near);
        scene.placements.push(Placement { label: "/n".into(), mesh: 1, local_to_world: Track::Static(DAffine3::IDENTITY), visibility: None });
        (scene, [[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    }

    #[test]
    fn stage_pictures_are_separate_renders_downsampled() {
        // 41 x 21 fine pixels: the box filter drops the last column and row.
        let (scene, colors) = two_quads();
        let view = EyeView::new(&rig(), Side::Left, &Resolution { width: 41, height: 21, pixel_aspect: 1.0 });
        let all = RenderInput { scene: &scene, colors: &colors, hidden: &[] };
        let hidden = [false, true];
        let far_only = RenderInput { scene: &scene, colors: &colors, hidden: &hidden };
        let stages = render_eye_stages(&all, 0, &view, &[1, 2], 2);
        assert_eq!(stages[0], render_eye(&far_only, 0, &view).image.downsample(2));
        assert_eq!(stages[1], render_eye(&all, 0, &view).image.downsample(2));
        assert_eq!((stages[0].width, stages[0].height), (20, 10));
        assert_ne!(stages[0], stages[1]);
        // The sky shows where nothing is drawn: a view of nothing is the
        // gradient, SKY_TOP on the first row and SKY_BOTTOM on the last.
        let nothing = RenderInput { scene: &scene, colors: &colors, hidden: &[true, true] };
        let sky = render_eye(&nothing, 0, &view).image;
        assert_eq!((sky.get(7, 0), sky.get(7, 20)), (SKY_TOP, SKY_BOTTOM));
    }

    #[test]
    fn bands_draw_what_one_band_draws() {
        let (scene, colors) = two_quads();
        let input = RenderInput { scene: &scene, colors: &colors, hidden: &[] };
        let view = EyeView::new(&rig(), Side::Right, &Resolution { width: 64, height: 31, pixel_aspect: 1.0 });
        let drawn = |band_rows: i64| {
            let mut t = Target::empty();
            t.reset(64, 31);
            t.band_rows = band_rows;
            t.draw(&input, 0, &view, 0..2);
            (t.inv_depth.iter().map(|d| d.to_bits()).collect::<Vec<_>>(), t.color.clone())
        };
        let whole = drawn(31);
        assert!(whole.1.iter().any(|&c| c & DRAWN != 0 && c & 0xff0000 == 0 && c & 0xff != 0) && whole.1.iter().any(|&c| c & 0xff0000 != 0), "both quads show");
        for rows in [1, 2, 7, 30] {
            assert!(drawn(rows) == whole, "{rows} rows per band");
        }
    }

    #[test]
    fn a_run_fills_the_same_bits_at_any_vector_width() {
        // Whatever `fill` dispatches to (AVX2 where the CPU has it) against
        // the portable loop, on a run with ties and losers.
        let span = RowSpan { edges: [[0.37, -1.25], [-0.61, 40.5], [0.24, -3.0]], by: [0.125, -7.75, 2.5], w: [0.1, 0.0625, 0.3], area: 37.25, color: 0x123456 | DRAWN };
        let centers: Vec<f64> = (0..37).map(|x| x as f64 + 0.5).collect();
        let mut probe = Vec::new();
        span.fill_portable(&centers, &mut probe, &mut vec![0.0; 37], &mut vec![0; 37]);
        // Stored depths: some nearer, some farther, one equal.
        let stored: Vec<f64> = probe.iter().enumerate().map(|(i, &d)| [d * 0.5, d * 2.0, d][i % 3]).collect();
        let (mut d1, mut c1, mut d2, mut c2) = (stored.clone(), vec![7u64; 37], stored.clone(), vec![7u64; 37]);
        span.fill(&centers, &mut Vec::new(), &mut d1, &mut c1);
        span.fill_portable(&centers, &mut Vec::new(), &mut d2, &mut c2);
        assert_eq!(d1.iter().map(|d| d.to_bits()).collect::<Vec<_>>(), d2.iter().map(|d| d.to_bits()).collect::<Vec<_>>());
        assert_eq!(c1, c2);
        // Exactly the pixels whose stored depth was below the run's: i % 3 == 0.
        assert!(c1.iter().enumerate().all(|(i, &c)| (c == span.color) == (i % 3 == 0 && probe[i] > 0.0)));
    }

    #[test]
    fn a_reused_target_renders_as_a_new_one() {
        // Same thread: the second render of `a` reuses the target `b` left.
        let (scene, colors) = two_quads();
        let input = RenderInput { scene: &scene, colors: &colors, hidden: &[] };
        let a = EyeView::new(&rig(), Side::Left, &Resolution { width: 40, height: 20, pixel_aspect: 1.0 });
        let b = EyeView::new(&rig(), Side::Right, &Resolution { width: 90, height: 45, pixel_aspect: 1.0 });
        let first = render_eye(&input, 0, &a);
        render_eye(&input, 0, &b);
        let again = render_eye(&input, 0, &a);
        assert_eq!(first.image, again.image);
        assert_eq!(first.depth, again.depth);
    }

    #[test]
    fn nearer_geometry_wins() {
        let res = Resolution { width: 40, height: 20, pixel_aspect: 1.0 };
        let far = [Vec3::new(-50.0, -50.0, -20.0), Vec3::new(50.0, -50.0, -20.0), Vec3::new(50.0, 50.0, -20.0), Vec3::new(-50.0, 50.0, -20.0)];
        let mut scene = quad_scene(far);
        let near = Mesh::from_polygons("/n".into(), Track::Static(far.iter().map(|p| Vec3::new(p.x * 0.01, p.y * 0.01, -5.0)).collect()), &[4], &[0, 1, 2, 3], &[], false).unwrap();
        scene.meshes.push(near);
        scene.placements.push(Placement { label: "/n".into(), mesh: 1, local_to_world: Track::Static(DAffine3::IDENTITY), visibility: None });
        let colors = [[1.0f32, 0.0, 0.0], [0.0, 0.0, 1.0]];
        let input = RenderInput { scene: &scene, colors: &colors, hidden: &[] };
        let out = render_eye(&input, 0, &EyeView::new(&rig(), Side::Left, &res));
        let c = out.image.get(20, 10);
        assert!(c[2] > 0 && c[0] == 0, "{c:?}");
        assert!((out.depth_range().unwrap().0 - 5.0).abs() < 1e-4);
        let hidden = [false, true];
        let input = RenderInput { scene: &scene, colors: &colors, hidden: &hidden };
        let out = render_eye(&input, 0, &EyeView::new(&rig(), Side::Left, &res));
        assert!(out.image.get(20, 10)[0] > 0);
    }
}
