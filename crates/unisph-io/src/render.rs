//! Preview images of frames: every particle drawn as a shaded sphere through a z-buffer, under
//! a perspective camera, coloured by an attribute with a colour bar, encoded as PNG.
//!
//! Each particle is a sphere of the particle radius: its disc on the screen (radius f R / z) is
//! filled where the sphere's front surface is nearer than what is drawn there, shaded by its
//! normal (ambient, diffuse and a little specular light from the upper left). The image is cut
//! into bands of rows drawn in parallel, each taking the particles that reach it in their
//! order, so the image is the same on any number of threads.

use rayon::prelude::*;

/// A perspective camera looking from `position` at `target`, y up.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    pub position: [f32; 3],
    pub target: [f32; 3],
    /// Vertical field of view (degrees).
    pub fov: f32,
}

/// The vertical field of view of a framed camera (degrees).
pub const DEFAULT_FOV: f32 = 35.0;

fn sub(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn dot(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn cross(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
fn normalize(a: [f32; 3]) -> [f32; 3] {
    let l = dot(a, a).sqrt().max(1e-30);
    [a[0] / l, a[1] / l, a[2] / l]
}

impl Camera {
    /// A camera that shows the box `lo`–`hi` whole in an image of `aspect` = width / height:
    /// from the front (+z), 30° to the right and 25° above, at the distance where the box's
    /// bounding sphere fills the narrower field of view.
    pub fn framing(lo: [f32; 3], hi: [f32; 3], aspect: f32) -> Self {
        let c = [0, 1, 2].map(|a| 0.5 * (lo[a] + hi[a]));
        let radius = (0.5 * dot(sub(hi, lo), sub(hi, lo)).sqrt()).max(1e-6);
        let (az, el) = (30f32.to_radians(), 25f32.to_radians());
        let dir = [az.sin() * el.cos(), el.sin(), az.cos() * el.cos()];
        let half = (0.5 * DEFAULT_FOV).to_radians();
        let half = half.min((half.tan() * aspect.min(1.0)).atan());
        let dist = 1.05 * radius / half.sin();
        Self {
            position: [0, 1, 2].map(|a| c[a] + dist * dir[a]),
            target: c,
            fov: DEFAULT_FOV,
        }
    }

    /// The camera's frame: forward, right, up (unit vectors) and the focal length in pixels for
    /// an image `height` pixels high.
    fn basis(&self, height: u32) -> ([f32; 3], [f32; 3], [f32; 3], f32) {
        let f = normalize(sub(self.target, self.position));
        let up = if f[1].abs() > 0.999 {
            [0.0, 0.0, -1.0]
        } else {
            [0.0, 1.0, 0.0]
        };
        let r = normalize(cross(f, up));
        let u = cross(r, f);
        let focal = 0.5 * height as f32 / (0.5 * self.fov.to_radians()).tan();
        (f, r, u, focal)
    }

    /// Where `p` lands in an image of `width` × `height`: pixel x, y (y down) and depth along
    /// the view (None behind the camera).
    pub fn project(&self, p: [f32; 3], width: u32, height: u32) -> Option<(f32, f32, f32)> {
        let (f, r, u, focal) = self.basis(height);
        let d = sub(p, self.position);
        let z = dot(d, f);
        (z > 1e-6).then(|| {
            (
                0.5 * width as f32 + focal * dot(d, r) / z,
                0.5 * height as f32 - focal * dot(d, u) / z,
                z,
            )
        })
    }
}

/// How particles are coloured.
#[derive(Clone, Debug)]
pub enum Coloring {
    /// One value per particle on the colour map from `min` to `max`, with a colour bar labelled
    /// `label` (the attribute and its unit).
    Values {
        values: Vec<f32>,
        min: f32,
        max: f32,
        label: String,
    },
    /// One category per particle (a material), from a fixed palette.
    Categories(Vec<u32>),
    /// One colour for all.
    Plain,
}

/// The colouring by attribute `name`: `values` one per particle (`components` interleaved; a
/// vector is drawn by its length), on `range` or the values' own; `material` by category. The
/// colour bar's label gives the unit the methods declare for the field.
pub fn coloring_of(
    name: &str,
    components: usize,
    values: &[f32],
    range: Option<(f32, f32)>,
) -> Coloring {
    let per: Vec<f32> = match components {
        0 | 1 => values.to_vec(),
        c => values
            .chunks_exact(c)
            .map(|v| v.iter().map(|x| x * x).sum::<f32>().sqrt())
            .collect(),
    };
    if name == "material" {
        return Coloring::Categories(per.iter().map(|&m| m.max(0.0) as u32).collect());
    }
    let (min, max) = range.unwrap_or_else(|| {
        per.iter()
            .filter(|x| x.is_finite())
            .fold((f32::INFINITY, f32::NEG_INFINITY), |(l, h), &x| {
                (l.min(x), h.max(x))
            })
    });
    let (min, max) = if min <= max { (min, max) } else { (0.0, 1.0) };
    let unit = unisph::methods::fields()
        .iter()
        .find(|f| f.name == name)
        .map_or("", |f| f.unit);
    let label = match (components > 1, unit) {
        (true, u) => format!("|{name}| ({u})"),
        (false, "" | "1") => name.to_string(),
        (false, u) => format!("{name} ({u})"),
    };
    Coloring::Values {
        values: per,
        min,
        max,
        label,
    }
}

/// A solver number as the renderer's.
#[allow(clippy::unnecessary_cast)] // f32 to f32 in the default build, f64 to f32 in the other
pub fn to_f32(x: unisph::Real) -> f32 {
    x as f32
}

/// The solver's positions as the renderer's points.
pub fn points_of(x: &[unisph::Vec3]) -> Vec<[f32; 3]> {
    x.iter().map(|p| p.to_array().map(to_f32)).collect()
}

/// A field's values for [`coloring_of`]: components per particle and the values interleaved.
pub fn flat_values(values: &unisph::field::FieldValues) -> (usize, Vec<f32>) {
    use unisph::field::FieldValues;
    match values {
        FieldValues::Vector(v) => (3, points_of(v).concat()),
        FieldValues::Scalar(v) => (1, v.iter().map(|&x| to_f32(x)).collect()),
        FieldValues::Integer(v) => (1, v.iter().map(|&x| x as f32).collect()),
    }
}

/// The colouring of a world's particles by `attribute` (None: one colour) on `range` or the
/// values' own; the fields there are if the world has no such field.
pub fn world_coloring(
    world: &unisph::World,
    attribute: Option<&str>,
    range: Option<(f32, f32)>,
) -> Result<Coloring, Vec<&'static str>> {
    let Some(name) = attribute else {
        return Ok(Coloring::Plain);
    };
    let fields = world.fields();
    let values = fields
        .iter()
        .any(|f| f.name == name)
        .then(|| world.field(name))
        .flatten()
        .ok_or_else(|| fields.iter().map(|f| f.name).collect::<Vec<_>>())?;
    let (components, flat) = flat_values(&values);
    Ok(coloring_of(name, components, &flat, range))
}

/// The camera that frames `points` (spheres of `radius`) and `lines` in an image of `aspect`.
pub fn framing_camera(
    points: &[[f32; 3]],
    radius: f32,
    lines: &[([f32; 3], [f32; 3])],
    aspect: f32,
) -> Camera {
    let (mut lo, mut hi) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
    let mut add = |p: [f32; 3], r: f32| {
        for a in 0..3 {
            lo[a] = lo[a].min(p[a] - r);
            hi[a] = hi[a].max(p[a] + r);
        }
    };
    points.iter().for_each(|&p| add(p, radius));
    lines.iter().for_each(|&(a, b)| {
        add(a, 0.0);
        add(b, 0.0);
    });
    if !(lo[0].is_finite() && hi[0].is_finite()) {
        (lo, hi) = ([-1.0; 3], [1.0; 3]);
    }
    Camera::framing(lo, hi, aspect)
}

/// An image of a world as it is: its particles coloured by `coloring`, its rigid bodies, its
/// walls' samples and `lines` faint, the time, seen by `camera`.
pub fn render_world(
    world: &unisph::World,
    coloring: &Coloring,
    camera: &Camera,
    size: (u32, u32),
    lines: &[([f32; 3], [f32; 3])],
) -> Image {
    let caption = format!("t = {:.3} s", world.time);
    let walls = wall_points(world);
    let bodies = crate::Frame::bodies(world)
        .map(|f| points_of(&f.positions))
        .unwrap_or_default();
    let decor = Decor {
        lines,
        caption: Some(&caption),
        font: system_font(),
        mesh: None,
        bodies: &bodies,
        walls: &walls,
    };
    let radius = to_f32(world.settings.particle_radius);
    render(
        &points_of(&world.particles.x),
        radius,
        coloring,
        camera,
        size,
        &decor,
    )
}

/// The static boundary samples of a world (its walls), as points.
pub fn wall_points(world: &unisph::World) -> Vec<[f32; 3]> {
    points_of(&world.boundary.x[..world.boundary.moving_start()])
}

/// The twelve edges of the box `lo`–`hi`.
pub fn box_edges(lo: [f32; 3], hi: [f32; 3]) -> Vec<([f32; 3], [f32; 3])> {
    let corner = |k: usize| [0, 1, 2].map(|a| if k >> a & 1 == 1 { hi[a] } else { lo[a] });
    let mut out = Vec::with_capacity(12);
    for k in 0..8 {
        for a in 0..3 {
            if k >> a & 1 == 0 {
                out.push((corner(k), corner(k | 1 << a)));
            }
        }
    }
    out
}

/// A TrueType font for the text of images and plots, from UNISPH_FONT or the usual system
/// places, read once.
pub fn system_font() -> Option<&'static [u8]> {
    static FONT: std::sync::OnceLock<Option<Vec<u8>>> = std::sync::OnceLock::new();
    FONT.get_or_init(|| {
        let candidates = std::env::var("UNISPH_FONT").into_iter().chain(
            [
                "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
                "/usr/share/fonts/TTF/DejaVuSans.ttf",
                "/usr/share/fonts/dejavu/DejaVuSans.ttf",
                "/System/Library/Fonts/Supplemental/Arial.ttf",
                "C:\\Windows\\Fonts\\arial.ttf",
            ]
            .into_iter()
            .map(String::from),
        );
        candidates.into_iter().find_map(|p| std::fs::read(p).ok())
    })
    .as_deref()
}

/// The colour map at `t` in [0, 1]: dark blue, blue, cyan, yellow, red.
pub fn colormap(t: f32) -> [u8; 3] {
    const STOPS: [[f32; 3]; 5] = [
        [0.05, 0.08, 0.45],
        [0.10, 0.40, 0.85],
        [0.20, 0.80, 0.80],
        [0.95, 0.85, 0.20],
        [0.80, 0.12, 0.08],
    ];
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        0.0
    } * (STOPS.len() - 1) as f32;
    let k = (t.floor() as usize).min(STOPS.len() - 2);
    let w = t - k as f32;
    [0, 1, 2].map(|c| ((STOPS[k][c] * (1.0 - w) + STOPS[k + 1][c] * w) * 255.0).round() as u8)
}

/// The palette of categories (materials).
const PALETTE: [[u8; 3]; 8] = [
    [40, 110, 220],
    [230, 140, 30],
    [60, 170, 80],
    [200, 50, 60],
    [140, 90, 190],
    [120, 80, 50],
    [220, 110, 180],
    [110, 110, 110],
];

/// An RGB image.
#[derive(Clone, Debug, PartialEq)]
pub struct Image {
    pub width: u32,
    pub height: u32,
    /// Row by row from the top, 3 bytes per pixel.
    pub rgb: Vec<u8>,
}

impl Image {
    fn new(width: u32, height: u32, color: [u8; 3]) -> Self {
        Self {
            width,
            height,
            rgb: color
                .iter()
                .copied()
                .cycle()
                .take(3 * width as usize * height as usize)
                .collect(),
        }
    }

    pub fn pixel(&self, x: u32, y: u32) -> [u8; 3] {
        let i = 3 * (y as usize * self.width as usize + x as usize);
        [self.rgb[i], self.rgb[i + 1], self.rgb[i + 2]]
    }

    fn blend(&mut self, x: i64, y: i64, color: [u8; 3], alpha: f32) {
        if x < 0 || y < 0 || x >= self.width as i64 || y >= self.height as i64 {
            return;
        }
        let i = 3 * (y as usize * self.width as usize + x as usize);
        for (px, &c) in self.rgb[i..i + 3].iter_mut().zip(&color) {
            let old = *px as f32;
            *px = (old + (c as f32 - old) * alpha.clamp(0.0, 1.0)).round() as u8;
        }
    }

    fn fill(&mut self, x0: u32, y0: u32, x1: u32, y1: u32, color: impl Fn(u32, u32) -> [u8; 3]) {
        for y in y0..y1.min(self.height) {
            for x in x0..x1.min(self.width) {
                let i = 3 * (y as usize * self.width as usize + x as usize);
                self.rgb[i..i + 3].copy_from_slice(&color(x, y));
            }
        }
    }

    /// The image as PNG bytes.
    pub fn png(&self) -> Vec<u8> {
        let mut out = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut out, self.width, self.height);
            enc.set_color(png::ColorType::Rgb);
            enc.set_depth(png::BitDepth::Eight);
            // Writing into a Vec fails only on a wrong length, which `rgb` cannot have.
            if let Ok(mut w) = enc.write_header() {
                let _ = w.write_image_data(&self.rgb);
            }
        }
        out
    }
}

/// Background of the images.
pub const BACKGROUND: [u8; 3] = [246, 246, 244];

/// The colour bar's pixels: x from `x0` to `x1`, y from `y0` (the maximum) to `y1` (the
/// minimum), ends excluded.
pub fn colorbar_rect(width: u32, height: u32) -> (u32, u32, u32, u32) {
    let x1 = width.saturating_sub(width / 12 + 8);
    let x0 = x1.saturating_sub((width / 60).max(8));
    (x0, height * 15 / 100, x1, height * 85 / 100)
}

/// Rows per band of the parallel drawing.
const BAND: u32 = 8;

/// The colour of walls' edges, drawn faint under the particles.
pub const WALL: [u8; 3] = [150, 150, 150];

/// What an image shows besides the particles.
#[derive(Clone, Copy, Debug, Default)]
pub struct Decor<'a> {
    /// Segments drawn faint under the particles (the edges of box walls), in metres.
    pub lines: &'a [([f32; 3], [f32; 3])],
    /// Written at the top left (the time).
    pub caption: Option<&'a str>,
    /// A TrueType font for the caption and the colour bar's labels (no text without one).
    pub font: Option<&'a [u8]>,
    /// A triangle mesh drawn with the particles, in [`SURFACE`] (the fluid's surface).
    pub mesh: Option<&'a crate::surface::Mesh>,
    /// Spheres of the particle radius drawn in [`BODY`] (rigid bodies' surface samples).
    pub bodies: &'a [[f32; 3]],
    /// Points drawn as faint dots under the particles (the walls' samples).
    pub walls: &'a [[f32; 3]],
}

/// The colour of rigid bodies.
pub const BODY: [u8; 3] = [160, 160, 168];

/// The colour of surface meshes.
pub const SURFACE: [u8; 3] = [70, 140, 215];

/// Draw a segment from `a` to `b` (m), clipped in front of the camera.
fn line(image: &mut Image, camera: &Camera, a: [f32; 3], b: [f32; 3]) {
    let (w, h) = (image.width, image.height);
    let (f, ..) = camera.basis(h);
    let near = 1e-3;
    let (za, zb) = (
        dot(sub(a, camera.position), f),
        dot(sub(b, camera.position), f),
    );
    if za < near && zb < near {
        return;
    }
    let lerp = |t: f32| [0, 1, 2].map(|k| a[k] + (b[k] - a[k]) * t);
    let (a, b) = match (za < near, zb < near) {
        (true, _) => (lerp((near - za) / (zb - za)), b),
        (_, true) => (a, lerp((near - za) / (zb - za))),
        _ => (a, b),
    };
    let (Some(pa), Some(pb)) = (camera.project(a, w, h), camera.project(b, w, h)) else {
        return;
    };
    let steps = (pb.0 - pa.0).abs().max((pb.1 - pa.1).abs()).ceil().min(1e5) as usize + 1;
    for k in 0..=steps {
        let t = k as f32 / steps as f32;
        let (x, y) = (pa.0 + (pb.0 - pa.0) * t, pa.1 + (pb.1 - pa.1) * t);
        image.blend(x as i64, y as i64, WALL, 0.8);
    }
}

/// Draw `points` as spheres of `radius` (m) seen by `camera` in an image `width` × `height`,
/// coloured by `coloring`, over the faint lines of `decor`, with its caption and the colour
/// bar's label and extremes when it has a font.
pub fn render(
    points: &[[f32; 3]],
    radius: f32,
    coloring: &Coloring,
    camera: &Camera,
    (width, height): (u32, u32),
    decor: &Decor,
) -> Image {
    let (caption, font) = (decor.caption, decor.font);
    let mut image = Image::new(width, height, BACKGROUND);
    for &(a, b) in decor.lines {
        line(&mut image, camera, a, b);
    }
    for &p in decor.walls {
        if let Some((x, y, _)) = camera.project(p, width, height) {
            image.blend(x as i64, y as i64, WALL, 0.12);
        }
    }
    let (f, r, u, focal) = camera.basis(height);
    // Screen disc of each particle: centre, radius (px), depth.
    let n_points = points.len();
    let all: Vec<[f32; 3]>;
    let points = if decor.bodies.is_empty() {
        points
    } else {
        all = points.iter().chain(decor.bodies).copied().collect();
        &all
    };
    let discs: Vec<Option<(f32, f32, f32, f32)>> = points
        .par_iter()
        .with_min_len(4096)
        .map(|&p| {
            let d = sub(p, camera.position);
            let z = dot(d, f);
            if z <= radius {
                return None;
            }
            let (sx, sy) = (
                0.5 * width as f32 + focal * dot(d, r) / z,
                0.5 * height as f32 - focal * dot(d, u) / z,
            );
            let rp = focal * radius / z;
            let inside = sx + rp >= 0.0
                && sx - rp < width as f32
                && sy + rp >= 0.0
                && sy - rp < height as f32;
            (inside && sx.is_finite() && sy.is_finite()).then_some((sx, sy, rp, z))
        })
        .collect();
    let bands = height.div_ceil(BAND) as usize;
    // The mesh's triangles on the screen: vertices (x, y, depth) and shade, binned like the
    // discs.
    let tris: Vec<Option<([[f32; 3]; 3], f32)>> = match decor.mesh {
        None => Vec::new(),
        Some(mesh) => {
            let verts: Vec<Option<[f32; 3]>> = mesh
                .vertices
                .par_iter()
                .map(|&p| {
                    let d = sub(p, camera.position);
                    let z = dot(d, f);
                    (z > 1e-6).then(|| {
                        [
                            0.5 * width as f32 + focal * dot(d, r) / z,
                            0.5 * height as f32 - focal * dot(d, u) / z,
                            z,
                        ]
                    })
                })
                .collect();
            let light_world = normalize([
                -0.45 * r[0] + 0.6 * u[0] - 0.65 * f[0],
                -0.45 * r[1] + 0.6 * u[1] - 0.65 * f[1],
                -0.45 * r[2] + 0.6 * u[2] - 0.65 * f[2],
            ]);
            mesh.triangles
                .par_iter()
                .map(|t| {
                    let v = t.map(|i| verts.get(i as usize).copied().flatten());
                    let [Some(a), Some(b), Some(c)] = v else {
                        return None;
                    };
                    let w = t.map(|i| mesh.vertices[i as usize]);
                    let n = normalize(cross(sub(w[1], w[0]), sub(w[2], w[0])));
                    Some(([a, b, c], 0.3 + 0.7 * dot(n, light_world).abs()))
                })
                .collect()
        }
    };
    let mut tri_members: Vec<Vec<u32>> = vec![Vec::new(); bands];
    for (i, t) in tris.iter().enumerate() {
        if let Some((v, _)) = t {
            let lo = v.iter().map(|p| p[1]).fold(f32::INFINITY, f32::min);
            let hi = v.iter().map(|p| p[1]).fold(f32::NEG_INFINITY, f32::max);
            if hi < 0.0 || lo >= height as f32 {
                continue;
            }
            let y0 = lo.floor().max(0.0) as u32 / BAND;
            let y1 = (hi.ceil().min(height as f32 - 1.0).max(0.0) as u32) / BAND;
            for b in y0..=y1.min(bands as u32 - 1) {
                tri_members[b as usize].push(i as u32);
            }
        }
    }
    let mut members: Vec<Vec<u32>> = vec![Vec::new(); bands];
    for (i, d) in discs.iter().enumerate() {
        if let Some((_, sy, rp, _)) = *d {
            let y0 = (sy - rp).floor().max(0.0) as u32 / BAND;
            let y1 = ((sy + rp).ceil().min(height as f32 - 1.0).max(0.0) as u32) / BAND;
            for b in y0..=y1.min(bands as u32 - 1) {
                members[b as usize].push(i as u32);
            }
        }
    }
    let color_of = |i: usize| -> [f32; 3] {
        if i >= n_points {
            return BODY.map(|v| v as f32 / 255.0);
        }
        let c = match coloring {
            Coloring::Values {
                values, min, max, ..
            } => {
                let span = (max - min).max(f32::MIN_POSITIVE);
                colormap((values.get(i).copied().unwrap_or(*min) - min) / span)
            }
            Coloring::Categories(k) => {
                PALETTE[k.get(i).copied().unwrap_or(0) as usize % PALETTE.len()]
            }
            Coloring::Plain => PALETTE[0],
        };
        c.map(|v| v as f32 / 255.0)
    };
    let light = normalize([-0.45, 0.6, 0.65]);
    let half = normalize([light[0], light[1], light[2] + 1.0]);
    let row_bytes = 3 * width as usize;
    image
        .rgb
        .par_chunks_mut(row_bytes * BAND as usize)
        .zip(members.par_iter().zip(tri_members.par_iter()))
        .enumerate()
        .for_each(|(b, (rows, (band, band_tris)))| {
            let y_start = b as u32 * BAND;
            let band_rows = (rows.len() / row_bytes) as u32;
            let mut depth = vec![f32::INFINITY; (width * band_rows) as usize];
            let surface = SURFACE.map(|v| v as f32 / 255.0);
            for &t in band_tris {
                let Some(([a, b, c], shade)) = tris[t as usize] else {
                    continue;
                };
                // Edge functions over the pixel centres; depth interpolated as 1/z.
                let area = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]);
                if area.abs() < 1e-12 {
                    continue;
                }
                let xs = [a[0], b[0], c[0]];
                let ys = [a[1], b[1], c[1]];
                let x0 = xs
                    .iter()
                    .fold(f32::INFINITY, |m, &x| m.min(x))
                    .floor()
                    .max(0.0) as u32;
                let x1 = (xs
                    .iter()
                    .fold(f32::NEG_INFINITY, |m, &x| m.max(x))
                    .ceil()
                    .max(0.0) as u32)
                    .min(width - 1);
                let y0 = (ys
                    .iter()
                    .fold(f32::INFINITY, |m, &y| m.min(y))
                    .floor()
                    .max(y_start as f32) as u32)
                    .max(y_start);
                let y1 = (ys
                    .iter()
                    .fold(f32::NEG_INFINITY, |m, &y| m.max(y))
                    .ceil()
                    .max(0.0) as u32)
                    .min(y_start + band_rows - 1);
                let color = surface.map(|v| (v * shade).clamp(0.0, 1.0) * 255.0);
                for y in y0..=y1 {
                    let py = y as f32 + 0.5;
                    for x in x0..=x1 {
                        let px = x as f32 + 0.5;
                        let w0 = ((b[0] - px) * (c[1] - py) - (b[1] - py) * (c[0] - px)) / area;
                        let w1 = ((c[0] - px) * (a[1] - py) - (c[1] - py) * (a[0] - px)) / area;
                        let w2 = 1.0 - w0 - w1;
                        if w0 < 0.0 || w1 < 0.0 || w2 < 0.0 {
                            continue;
                        }
                        let zs = 1.0 / (w0 / a[2] + w1 / b[2] + w2 / c[2]);
                        let k = ((y - y_start) * width + x) as usize;
                        if zs >= depth[k] {
                            continue;
                        }
                        depth[k] = zs;
                        let o = 3 * k;
                        for ch in 0..3 {
                            rows[o + ch] = color[ch].round() as u8;
                        }
                    }
                }
            }
            for &i in band {
                let Some((sx, sy, rp, z)) = discs[i as usize] else {
                    continue;
                };
                let base = color_of(i as usize);
                let x0 = (sx - rp).floor().max(0.0) as u32;
                let x1 = ((sx + rp).ceil() as u32).min(width - 1);
                let y0 = ((sy - rp).floor().max(y_start as f32) as u32).max(y_start);
                let y1 = ((sy + rp).ceil() as u32).min(y_start + band_rows - 1);
                for y in y0..=y1 {
                    let dy = (y as f32 + 0.5 - sy) / rp;
                    for x in x0..=x1 {
                        let dx = (x as f32 + 0.5 - sx) / rp;
                        let rho2 = dx * dx + dy * dy;
                        if rho2 >= 1.0 {
                            continue;
                        }
                        let nz = (1.0 - rho2).sqrt();
                        let zs = z - radius * nz;
                        let k = ((y - y_start) * width + x) as usize;
                        if zs >= depth[k] {
                            continue;
                        }
                        depth[k] = zs;
                        let n = [dx, -dy, nz];
                        let diffuse = dot(n, light).max(0.0);
                        let spec = dot(n, half).max(0.0).powi(24);
                        let shade = 0.3 + 0.7 * diffuse;
                        let o = 3 * k;
                        for c in 0..3 {
                            let v = base[c] * shade + 0.25 * spec;
                            rows[o + c] = (v.clamp(0.0, 1.0) * 255.0).round() as u8;
                        }
                    }
                }
            }
        });
    if let Coloring::Values {
        min, max, label, ..
    } = coloring
    {
        let (x0, y0, x1, y1) = colorbar_rect(width, height);
        let span = (y1 - y0 - 1).max(1) as f32;
        image.fill(x0, y0, x1, y1, |_, y| colormap((y1 - 1 - y) as f32 / span));
        if let Some(font) = font.and_then(|f| ab_glyph::FontRef::try_from_slice(f).ok()) {
            let px = (height as f32 / 40.0).max(11.0);
            let ink = [30, 30, 30];
            let right = |image: &mut Image, y: f32, t: &str| {
                let w = text_width(&font, px, t);
                text(image, &font, px, (x0 as f32 - 6.0 - w, y), t, ink);
            };
            right(&mut image, y0 as f32 + 0.35 * px, &number(*max));
            right(&mut image, y1 as f32 + 0.35 * px, &number(*min));
            let w = text_width(&font, px, label);
            text(
                &mut image,
                &font,
                px,
                ((x1 as f32 - w).max(0.0), y0 as f32 - 0.8 * px),
                label,
                ink,
            );
        }
    }
    if let (Some(c), Some(font)) = (
        caption,
        font.and_then(|f| ab_glyph::FontRef::try_from_slice(f).ok()),
    ) {
        let px = (height as f32 / 30.0).max(12.0);
        text(&mut image, &font, px, (0.6 * px, 1.4 * px), c, [30, 30, 30]);
    }
    image
}

/// A colour-bar label: 4 significant digits, exponent form outside [1e-3, 1e5).
fn number(v: f32) -> String {
    let a = v.abs();
    if a != 0.0 && !(1e-3..1e5).contains(&a) {
        format!("{v:.3e}")
    } else {
        let decimals = (3 - a.max(1e-3).log10().floor() as i32).max(0) as usize;
        let s = format!("{v:.decimals$}");
        let s = if decimals > 0 {
            s.trim_end_matches('0').trim_end_matches('.')
        } else {
            &s
        };
        if s == "-0" {
            "0".into()
        } else {
            s.into()
        }
    }
}

fn text_width(font: &ab_glyph::FontRef, px: f32, s: &str) -> f32 {
    use ab_glyph::{Font, ScaleFont};
    let f = font.as_scaled(px);
    s.chars().map(|c| f.h_advance(f.glyph_id(c))).sum()
}

/// Write `s` with its baseline starting at `at`.
fn text(
    image: &mut Image,
    font: &ab_glyph::FontRef,
    px: f32,
    at: (f32, f32),
    s: &str,
    ink: [u8; 3],
) {
    use ab_glyph::{Font, ScaleFont};
    let scaled = font.as_scaled(px);
    let mut x = at.0;
    for c in s.chars() {
        let id = scaled.glyph_id(c);
        let glyph = id.with_scale_and_position(px, ab_glyph::point(x, at.1));
        if let Some(outline) = font.outline_glyph(glyph) {
            let b = outline.px_bounds();
            outline.draw(|gx, gy, cov| {
                image.blend(
                    b.min.x as i64 + gx as i64,
                    b.min.y as i64 + gy as i64,
                    ink,
                    cov,
                );
            });
        }
        x += scaled.h_advance(id);
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    const SIZE: (u32, u32) = (320, 240);

    /// The pixels `keep` takes, their count and centroid.
    fn covered(image: &Image, keep: impl Fn([u8; 3]) -> bool) -> (usize, f32, f32) {
        let (mut n, mut sx, mut sy) = (0, 0.0, 0.0);
        for y in 0..image.height {
            for x in 0..image.width {
                if keep(image.pixel(x, y)) {
                    n += 1;
                    sx += x as f32 + 0.5;
                    sy += y as f32 + 0.5;
                }
            }
        }
        (n, sx / n.max(1) as f32, sy / n.max(1) as f32)
    }

    fn camera() -> Camera {
        Camera {
            position: [0.0, 0.0, 5.0],
            target: [0.0, 0.0, 0.0],
            fov: 40.0,
        }
    }

    // A sphere's silhouette under perspective: a disc of radius f R / √(z² − R²) about the
    // projection of its centre (to second order; the test spheres subtend a few degrees).
    fn expected_disc(cam: &Camera, c: [f32; 3], r: f32) -> (f32, f32, f32) {
        let (sx, sy, z) = cam.project(c, SIZE.0, SIZE.1).unwrap();
        let focal = 0.5 * SIZE.1 as f32 / (0.5 * cam.fov.to_radians()).tan();
        (sx, sy, focal * r / (z * z - r * r).sqrt())
    }

    #[test]
    fn spheres_and_a_plane_have_their_silhouettes_and_occlude_in_depth_order() {
        let cam = camera();
        // Two spheres side by side: coverage within 3 % of the disc, centroids within 2 px.
        let (a, b, r) = ([-0.8, 0.3, 0.0], [0.7, -0.4, 0.5], 0.35);
        let image = render(&[a, b], r, &Coloring::Plain, &cam, SIZE, &Decor::default());
        let discs = [expected_disc(&cam, a, r), expected_disc(&cam, b, r)];
        for (k, &(ex, ey, er)) in discs.iter().enumerate() {
            // The drawn pixels nearer this sphere's expected centre than the other's.
            let (ox, oy, _) = discs[1 - k];
            let mut hits = (0usize, 0.0f32, 0.0f32);
            for y in 0..SIZE.1 {
                for x in 0..SIZE.0 {
                    let (px, py) = (x as f32 + 0.5, y as f32 + 0.5);
                    let mine = (px - ex).powi(2) + (py - ey).powi(2);
                    let other = (px - ox).powi(2) + (py - oy).powi(2);
                    if image.pixel(x, y) != BACKGROUND && mine < other {
                        hits = (hits.0 + 1, hits.1 + px, hits.2 + py);
                    }
                }
            }
            let (n, cx, cy) = (hits.0, hits.1 / hits.0 as f32, hits.2 / hits.0 as f32);
            let area = std::f32::consts::PI * er * er;
            assert!(
                (n as f32 - area).abs() < 0.03 * area,
                "sphere {k}: {n} px, expected {area}"
            );
            assert!(
                (cx - ex).abs() < 2.0 && (cy - ey).abs() < 2.0,
                "sphere {k}: ({cx}, {cy}) vs ({ex}, {ey})"
            );
        }
        // Occlusion: a small near sphere in front of a big far one shows at the overlap; drawn
        // in either order.
        let (far, near) = ([0.0, 0.0, -1.0], [0.1, 0.0, 1.0]);
        for order in [[far, near], [near, far]] {
            let cats = if order[0] == far {
                vec![0, 1]
            } else {
                vec![1, 0]
            };
            let image = render(
                &order,
                0.4,
                &Coloring::Categories(cats),
                &cam,
                SIZE,
                &Decor::default(),
            );
            let (sx, sy, _) = cam.project(near, SIZE.0, SIZE.1).unwrap();
            let p = image.pixel(sx as u32, sy as u32);
            assert!(p[0] > p[2], "the near (orange) sphere is in front: {p:?}");
        }
        // A plane of particles facing the camera covers its projected square.
        let mut plane = Vec::new();
        for i in 0..40 {
            for j in 0..40 {
                plane.push([
                    -1.0 + 0.05 * i as f32 + 0.025,
                    -1.0 + 0.05 * j as f32 + 0.025,
                    0.0,
                ]);
            }
        }
        let image = render(
            &plane,
            0.036,
            &Coloring::Plain,
            &cam,
            SIZE,
            &Decor::default(),
        );
        let (n, cx, cy) = covered(&image, |p| p != BACKGROUND);
        let (x0, y0, _) = cam.project([-1.0, 1.0, 0.0], SIZE.0, SIZE.1).unwrap();
        let (x1, y1, _) = cam.project([1.0, -1.0, 0.0], SIZE.0, SIZE.1).unwrap();
        let area = (x1 - x0) * (y1 - y0);
        // Discs of radius 0.036 m on a 0.05 m lattice close every gap (half the cell's diagonal
        // is 0.0354 m) and reach 0.011 m past the square's edges: 2.2 % more than its area.
        assert!(
            (n as f32 - 1.022 * area).abs() < 0.02 * area,
            "{n} px vs {area}"
        );
        assert!((cx - 0.5 * SIZE.0 as f32).abs() < 2.0 && (cy - 0.5 * SIZE.1 as f32).abs() < 2.0);
    }

    #[test]
    fn a_mesh_covers_its_projection_and_occludes_in_depth_order() {
        let cam = camera();
        // A square of two triangles facing the camera at z = 0.
        let square = crate::surface::Mesh {
            vertices: vec![
                [-1.0, -0.5, 0.0],
                [1.0, -0.5, 0.0],
                [1.0, 0.5, 0.0],
                [-1.0, 0.5, 0.0],
            ],
            triangles: vec![[0, 1, 2], [0, 2, 3]],
        };
        let decor = Decor {
            mesh: Some(&square),
            ..Decor::default()
        };
        let image = render(&[], 0.1, &Coloring::Plain, &cam, SIZE, &decor);
        let (n, cx, cy) = covered(&image, |p| p != BACKGROUND);
        let (x0, y0, _) = cam.project([-1.0, 0.5, 0.0], SIZE.0, SIZE.1).unwrap();
        let (x1, y1, _) = cam.project([1.0, -0.5, 0.0], SIZE.0, SIZE.1).unwrap();
        let area = (x1 - x0) * (y1 - y0);
        assert!((n as f32 - area).abs() < 0.02 * area, "{n} px vs {area}");
        assert!((cx - 0.5 * SIZE.0 as f32).abs() < 1.0 && (cy - 0.5 * SIZE.1 as f32).abs() < 1.0);
        // A sphere in front of the square shows at its centre; one behind it does not.
        for (z, in_front) in [(0.5, true), (-0.5, false)] {
            let image = render(
                &[[0.0, 0.0, z]],
                0.2,
                &Coloring::Categories(vec![1]),
                &cam,
                SIZE,
                &decor,
            );
            let p = image.pixel(SIZE.0 / 2, SIZE.1 / 2);
            let orange = p[0] > p[2];
            assert_eq!(orange, in_front, "sphere at z = {z}: {p:?}");
        }
    }

    #[test]
    fn the_colour_bar_spans_the_attribute_range_and_threads_do_not_matter() {
        let cam = camera();
        let points: Vec<[f32; 3]> = (0..200)
            .map(|i| {
                [
                    (i % 20) as f32 * 0.1 - 1.0,
                    (i / 20) as f32 * 0.1 - 0.5,
                    0.0,
                ]
            })
            .collect();
        let values: Vec<f32> = (0..200).map(|i| 2.0 + i as f32 * 0.01).collect();
        let coloring = Coloring::Values {
            values,
            min: 2.0,
            max: 3.99,
            label: "speed (m/s)".into(),
        };
        let image = render(&points, 0.05, &coloring, &cam, SIZE, &Decor::default());
        let (x0, y0, x1, y1) = colorbar_rect(SIZE.0, SIZE.1);
        let mid = (x0 + x1) / 2;
        assert_eq!(image.pixel(mid, y0), colormap(1.0), "top: the maximum");
        assert_eq!(
            image.pixel(mid, y1 - 1),
            colormap(0.0),
            "bottom: the minimum"
        );
        // The lowest value's particle is drawn in the map's first colour, up to its shading.
        let one = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        let again = one.install(|| render(&points, 0.05, &coloring, &cam, SIZE, &Decor::default()));
        assert_eq!(image, again);
        assert_eq!(number(3.99), "3.99");
        assert_eq!(number(101325.0), "1.013e5");
        assert_eq!(number(0.0), "0");
        assert_eq!(number(29930.14), "29930");
        assert_eq!(number(4.51442), "4.514");
        assert_eq!(number(0.012345), "0.01235");
    }
}
