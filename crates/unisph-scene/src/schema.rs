//! The scene schema. Every number is SI; each field says its unit.
//!
//! Method blocks (`"pressure": {"method": "wcsph", ...}`) and objects (`{"type": "fluid_block", ...}`)
//! are picked by name. They are read in two stages, first as JSON values and then by their tag, so
//! that an error deep inside one still names its full JSON path.

use std::borrow::Cow;
use std::collections::BTreeMap;

use schemars::{JsonSchema, Schema, SchemaGenerator};
use serde::de::DeserializeOwned;
use serde::Deserialize;
use serde_json::{json, Value};

use unisph::methods;
use unisph::params::{Args, Kind, MethodSpec, Param};
use unisph::stage::{MaterialMethod, SlotSpec};

use crate::error::{join, SceneError};

/// A unisph scene.
#[derive(Deserialize, JsonSchema, Debug, Clone)]
#[serde(deny_unknown_fields)]
pub struct Scene {
    /// Solver settings.
    pub simulation: Simulation,
    /// Materials by name; objects refer to them.
    #[schemars(with = "BTreeMap<String, MaterialSchema>")]
    pub materials: BTreeMap<String, Value>,
    /// Fluid blocks, containers and walls.
    #[schemars(with = "Vec<Object>")]
    pub objects: Vec<Value>,
    /// What is written per frame.
    #[serde(default)]
    pub output: Output,
}

/// Global solver settings.
#[derive(Deserialize, JsonSchema, Debug, Clone)]
#[serde(deny_unknown_fields)]
pub struct Simulation {
    /// Particle radius r (m). Particles are sampled at spacing d = 2r.
    pub particle_radius: f64,
    /// Kernel support radius h (m). Default 4r.
    #[serde(default)]
    pub support_radius: Option<f64>,
    /// Kernel for densities and pressure forces.
    #[serde(default)]
    pub kernel: KernelName,
    /// Simulated time at which the run ends (s).
    pub end_time: f64,
    /// Frames written per simulated second (1/s). Frame 0 is the initial state.
    #[serde(default = "default_frame_rate")]
    pub frame_rate: f64,
    /// Gravitational acceleration (m/s²).
    #[serde(default = "default_gravity")]
    pub gravity: [f64; 3],
    /// Adaptive time step limits.
    #[serde(default)]
    pub time_step: TimeStep,
    /// Pressure solver, picked by `method`.
    #[schemars(with = "PressureSchema")]
    pub pressure: Value,
    /// Steps between Z-order reorders of the particle arrays, for memory coherence (0 = never).
    #[serde(default = "default_reorder")]
    pub reorder_interval: u64,
    /// Speed above which a particle counts as blown up and the run stops (m/s).
    #[serde(default = "default_max_speed")]
    pub max_speed: f64,
    /// Contact distance between particles of different bodies, a fluid counting as one, in
    /// particle spacings (dimensionless, in [0, 1); 0 switches the guard off). After the pressure
    /// solve, pairs that would end the step closer get the inelastic impulse that keeps them at
    /// this distance. Acts only in scenes with elastic bodies.
    #[serde(default = "default_contact_distance")]
    pub contact_distance: f64,
    /// Periodic axes: a particle leaving through one face of a named axis comes back through the
    /// other, and neighbours see each other across the faces (channel flows, shear flows).
    #[serde(default)]
    pub periodic: PeriodicAxes,
}

/// The periodic axes of the domain, each as `[min, max]` (m). The period max − min must be a whole
/// number of particle spacings d (so the lattice closes across the faces) and at least twice the
/// support radius. Elastic bodies cannot live in a periodic domain yet.
#[derive(Deserialize, JsonSchema, Debug, Clone, Default)]
#[serde(deny_unknown_fields)]
pub struct PeriodicAxes {
    #[serde(default)]
    pub x: Option<[f64; 2]>,
    #[serde(default)]
    pub y: Option<[f64; 2]>,
    #[serde(default)]
    pub z: Option<[f64; 2]>,
}

fn default_frame_rate() -> f64 {
    30.0
}
fn default_gravity() -> [f64; 3] {
    [0.0, -9.81, 0.0]
}
fn default_reorder() -> u64 {
    100
}
fn default_contact_distance() -> f64 {
    unisph::contact::ContactGuard::default().distance as f64
}
fn default_max_speed() -> f64 {
    1000.0
}

#[derive(Deserialize, JsonSchema, Debug, Clone, Copy, Default, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum KernelName {
    /// Cubic spline (Monaghan M4 rescaled to support h).
    #[default]
    CubicSpline,
    /// Wendland C2.
    WendlandC2,
}

/// Adaptive time step: Δt = min(stability limits), clamped to [min, max].
#[derive(Deserialize, JsonSchema, Debug, Clone)]
#[serde(deny_unknown_fields)]
pub struct TimeStep {
    /// Courant number λ in Δt ≤ λ d / v_max (dimensionless).
    #[serde(default = "default_cfl")]
    pub cfl: f64,
    /// Smallest accepted step (s); a stability limit below it stops the run.
    #[serde(default = "default_dt_min")]
    pub min: f64,
    /// Largest step (s).
    #[serde(default = "default_dt_max")]
    pub max: f64,
    /// Largest first step (s). Implicit solvers build the hydrostatic pressure of a column over
    /// their first steps; a small first step keeps each of them within the iteration limit.
    #[serde(default = "default_dt_initial")]
    pub initial: f64,
    /// Largest factor by which a step may exceed the stability limit of the step before
    /// (dimensionless, ≥ 1).
    #[serde(default = "default_dt_growth")]
    pub growth: f64,
}

fn default_cfl() -> f64 {
    0.4
}
fn default_dt_min() -> f64 {
    1e-7
}
fn default_dt_max() -> f64 {
    5e-3
}
fn default_dt_initial() -> f64 {
    1e-3
}
fn default_dt_growth() -> f64 {
    1.25
}

impl Default for TimeStep {
    fn default() -> Self {
        Self {
            cfl: default_cfl(),
            min: default_dt_min(),
            max: default_dt_max(),
            initial: default_dt_initial(),
            growth: default_dt_growth(),
        }
    }
}

/// Output per frame.
#[derive(Deserialize, JsonSchema, Debug, Clone)]
#[serde(deny_unknown_fields)]
pub struct Output {
    /// File formats: `vtu` (binary VTK unstructured grid + a `.pvd` series, for ParaView) and/or
    /// `ply` (binary little-endian, for Blender and Houdini).
    #[serde(default = "default_formats")]
    pub formats: Vec<Format>,
    /// Per-particle attributes written beside the positions: the particles' own fields and
    /// those of the scene's methods.
    #[serde(default = "default_attributes")]
    #[schemars(with = "Vec<AttributeSchema>")]
    pub attributes: Vec<String>,
    /// The camera of the images of `unisph render` and `run --preview` (default: one that frames
    /// every frame and the box containers from the front right, above).
    #[serde(default)]
    pub camera: Option<CameraSpec>,
    /// The reconstruction of the `surface` format and of `unisph mesh`.
    #[serde(default)]
    pub surface: SurfaceSpec,
}

impl Default for Output {
    fn default() -> Self {
        Self {
            formats: default_formats(),
            attributes: default_attributes(),
            camera: None,
            surface: SurfaceSpec::default(),
        }
    }
}

/// A perspective camera, y up.
#[derive(Deserialize, JsonSchema, Debug, Clone, Copy, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct CameraSpec {
    /// Where the camera is (m).
    pub position: [f64; 3],
    /// The point it looks at (m), not its position.
    pub target: [f64; 3],
    /// Vertical field of view (degrees), between 1 and 170.
    #[serde(default = "default_fov")]
    pub fov: f64,
}

fn default_fov() -> f64 {
    35.0
}

impl CameraSpec {
    /// Position, target and field of view as the renderer takes them.
    pub fn as_f32(&self) -> ([f32; 3], [f32; 3], f32) {
        let f = |p: [f64; 3]| p.map(|x| x as f32);
        (f(self.position), f(self.target), self.fov as f32)
    }
}

fn default_formats() -> Vec<Format> {
    vec![Format::Vtu]
}
fn default_attributes() -> Vec<String> {
    ["velocity", "density", "pressure", "material"]
        .map(String::from)
        .to_vec()
}

#[derive(Deserialize, JsonSchema, Debug, Clone, Copy, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum Format {
    Vtu,
    Ply,
    /// The fluid's surface as a triangle mesh per frame (OBJ, `surface/`), by splashsurf with
    /// `output.surface`.
    Surface,
}

/// Surface reconstruction (splashsurf): lengths in multiples of the particle radius r.
#[derive(Deserialize, JsonSchema, Debug, Clone, Copy, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SurfaceSpec {
    /// Smoothing length of the reconstruction's kernel (× r, 1 to 10); its support is twice
    /// it, so 2 is the solver's support of 4r.
    #[serde(default = "default_smoothing_length")]
    pub smoothing_length: f64,
    /// Edge of the marching-cubes cells (× r, 0.1 to 4).
    #[serde(default = "default_cube_size")]
    pub cube_size: f64,
    /// The iso-surface as a fraction of the rest density (0.05 to 1.5).
    #[serde(default = "default_iso")]
    pub iso_surface_threshold: f64,
}

impl Default for SurfaceSpec {
    fn default() -> Self {
        Self {
            smoothing_length: default_smoothing_length(),
            cube_size: default_cube_size(),
            iso_surface_threshold: default_iso(),
        }
    }
}

fn default_smoothing_length() -> f64 {
    2.0
}
fn default_cube_size() -> f64 {
    0.5
}
fn default_iso() -> f64 {
    0.6
}

/// Declares an enum picked by a tag field, with its schema and a path-keeping parser.
macro_rules! tagged {
    ($(#[$m:meta])* $name:ident, $tag:literal, { $($(#[$vm:meta])* $key:literal => $variant:ident($ty:ty)),* $(,)? }) => {
        $(#[$m])*
        #[derive(JsonSchema, Debug, Clone)]
        #[serde(tag = $tag)]
        pub enum $name {
            $($(#[$vm])* #[serde(rename = $key)] $variant($ty)),*
        }

        impl $name {
            /// Parse from a JSON value at `path`.
            pub fn parse(v: &Value, path: &str) -> Result<Self, SceneError> {
                let names = [$($key),*];
                let Some(obj) = v.as_object() else {
                    return Err(SceneError::at(path, format!("expected an object with a \"{}\" field, found {}", $tag, kind(v))));
                };
                let tag = match obj.get($tag) {
                    Some(Value::String(s)) => s.as_str(),
                    Some(other) => return Err(SceneError::at(join(path, $tag), format!("expected a string, found {}", kind(other)))),
                    None => return Err(SceneError::at(path, format!("missing field `{}` (one of {})", $tag, quoted(&names)))),
                };
                let mut rest = obj.clone();
                rest.remove($tag);
                let rest = Value::Object(rest);
                match tag {
                    $($key => Ok(Self::$variant(typed(&rest, path)?)),)*
                    other => Err(SceneError::at(join(path, $tag), format!("unknown {} `{other}`, expected one of {}", $tag, quoted(&names)))),
                }
            }
        }
    };
}

tagged!(
    /// A scene object.
    Object, "type", {
        /// A box filled with fluid on a cubic lattice of spacing d.
        "fluid_block" => FluidBlock(FluidBlockSpec),
        /// A ball of fluid (a droplet) on a cubic lattice of spacing d; with `scale`, an
        /// ellipsoid.
        "fluid_sphere" => FluidSphere(FluidSphereSpec),
        /// A static box container whose inner faces are `min` and `max`.
        "box_container" => BoxContainer(BoxContainerSpec),
        /// A static wall sampled from a Wavefront OBJ triangle mesh.
        "mesh_wall" => MeshWall(MeshWallSpec),
        /// A solid box of wall samples on the lattice of spacing d (a plate, a floor), optionally
        /// with a surface velocity.
        "wall_block" => WallBlock(WallBlockSpec),
        /// An elastic body: a box filled on a cubic lattice of spacing d.
        "elastic_block" => ElasticBlock(ElasticBlockSpec),
        /// An elastic body: the inside of a closed OBJ triangle mesh, on a cubic lattice of
        /// spacing d.
        "elastic_mesh" => ElasticMesh(ElasticMeshSpec),
        /// A rigid box (Gissler et al. 2019): surface samples, mass and inertia from its volume.
        "rigid_box" => RigidBox(RigidBoxSpec),
        /// A rigid sphere.
        "rigid_sphere" => RigidSphere(RigidSphereSpec),
        /// A rigid body bounded by a closed OBJ triangle mesh (outward winding).
        "rigid_mesh" => RigidMesh(RigidMeshSpec),
    }
);

#[derive(Deserialize, JsonSchema, Debug, Clone)]
#[serde(deny_unknown_fields)]
pub struct RigidBoxSpec {
    /// Lower corner (m).
    pub min: [f64; 3],
    /// Upper corner (m).
    pub max: [f64; 3],
    #[serde(flatten)]
    pub body: RigidProps,
}

#[derive(Deserialize, JsonSchema, Debug, Clone)]
#[serde(deny_unknown_fields)]
pub struct RigidSphereSpec {
    /// Centre (m).
    pub center: [f64; 3],
    /// Radius (m).
    pub radius: f64,
    #[serde(flatten)]
    pub body: RigidProps,
}

#[derive(Deserialize, JsonSchema, Debug, Clone)]
#[serde(deny_unknown_fields)]
pub struct RigidMeshSpec {
    /// Path of the OBJ file, relative to the scene file. The mesh must be closed.
    pub path: String,
    /// Uniform scale applied to the mesh's vertices (dimensionless).
    #[serde(default = "default_scale")]
    pub scale: f64,
    /// Translation applied after scaling (m).
    #[serde(default)]
    pub translation: [f64; 3],
    #[serde(flatten)]
    pub body: RigidProps,
}

/// What a rigid body is made of and how it starts.
#[derive(Deserialize, JsonSchema, Debug, Clone, Default)]
pub struct RigidProps {
    /// Density of the solid (kg/m³); give this or `mass`.
    #[serde(default)]
    pub density: Option<f64>,
    /// Mass of the body (kg); give this or `density`.
    #[serde(default)]
    pub mass: Option<f64>,
    /// Initial velocity of the centre of mass (m/s).
    #[serde(default)]
    pub velocity: [f64; 3],
    /// Initial angular velocity about the centre of mass (rad/s).
    #[serde(default)]
    pub angular_velocity: [f64; 3],
    /// Coulomb friction coefficient against other bodies and walls (dimensionless, ≥ 0).
    #[serde(default = "default_friction")]
    pub friction: f64,
    /// Moved by its velocity alone: it pushes, nothing pushes it (a paddle, a lid).
    #[serde(default)]
    pub kinematic: bool,
    /// Initial rotation about the body's centre (degrees): about x, then y, then z.
    #[serde(default)]
    pub rotation: [f64; 3],
}

fn default_friction() -> f64 {
    0.2
}

#[derive(Deserialize, JsonSchema, Debug, Clone)]
#[serde(deny_unknown_fields)]
pub struct ElasticBlockSpec {
    /// Name of a material in `materials` that has an `elasticity` block.
    pub material: String,
    /// Lower corner (m).
    pub min: [f64; 3],
    /// Upper corner (m).
    pub max: [f64; 3],
    #[serde(flatten)]
    pub motion: BodyMotion,
}

#[derive(Deserialize, JsonSchema, Debug, Clone)]
#[serde(deny_unknown_fields)]
pub struct ElasticMeshSpec {
    /// Name of a material in `materials` that has an `elasticity` block.
    pub material: String,
    /// Path of the OBJ file, relative to the scene file. The mesh must be closed.
    pub path: String,
    /// Uniform scale applied to the mesh's vertices (dimensionless).
    #[serde(default = "default_scale")]
    pub scale: f64,
    /// Translation applied after scaling (m).
    #[serde(default)]
    pub translation: [f64; 3],
    #[serde(flatten)]
    pub motion: BodyMotion,
}

/// Initial motion and clamping of an elastic body.
#[derive(Deserialize, JsonSchema, Debug, Clone, Default)]
pub struct BodyMotion {
    /// Initial velocity of the body's centre (m/s).
    #[serde(default)]
    pub velocity: [f64; 3],
    /// Initial angular velocity about the body's centre of mass (rad/s).
    #[serde(default)]
    pub angular_velocity: [f64; 3],
    /// Particles inside this box are clamped: they never move (a Dirichlet boundary).
    #[serde(default)]
    pub fixed: Option<FixedBox>,
}

#[derive(Deserialize, JsonSchema, Debug, Clone)]
#[serde(deny_unknown_fields)]
pub struct FixedBox {
    /// Lower corner (m).
    pub min: [f64; 3],
    /// Upper corner (m).
    pub max: [f64; 3],
}

#[derive(Deserialize, JsonSchema, Debug, Clone)]
#[serde(deny_unknown_fields)]
pub struct FluidBlockSpec {
    /// Name of a material in `materials`.
    pub material: String,
    /// Lower corner (m).
    pub min: [f64; 3],
    /// Upper corner (m).
    pub max: [f64; 3],
    /// Initial velocity (m/s).
    #[serde(default)]
    pub velocity: [f64; 3],
}

#[derive(Deserialize, JsonSchema, Debug, Clone)]
#[serde(deny_unknown_fields)]
pub struct FluidSphereSpec {
    /// Name of a material in `materials`.
    pub material: String,
    /// Centre (m).
    pub center: [f64; 3],
    /// Radius (m).
    pub radius: f64,
    /// Semi-axes of an ellipsoid as multiples of `radius`, along x, y and z (dimensionless).
    #[serde(default = "unit_scale")]
    pub scale: [f64; 3],
    /// Initial velocity (m/s).
    #[serde(default)]
    pub velocity: [f64; 3],
}

fn unit_scale() -> [f64; 3] {
    [1.0; 3]
}

#[derive(Deserialize, JsonSchema, Debug, Clone)]
#[serde(deny_unknown_fields)]
pub struct BoxContainerSpec {
    /// Lower inner corner (m).
    pub min: [f64; 3],
    /// Upper inner corner (m).
    pub max: [f64; 3],
    /// Leave the top face (the one against gravity's largest component) open.
    #[serde(default)]
    pub open_top: bool,
    /// Layers of boundary samples behind each face (1–4).
    #[serde(default = "default_layers")]
    pub layers: u32,
}

fn default_layers() -> u32 {
    2
}

#[derive(Deserialize, JsonSchema, Debug, Clone)]
#[serde(deny_unknown_fields)]
pub struct WallBlockSpec {
    /// Lower corner (m).
    pub min: [f64; 3],
    /// Upper corner (m).
    pub max: [f64; 3],
    /// Surface velocity (m/s). The samples stay in place: this is the velocity the viscous wall
    /// terms see, so it should lie along the wall's surface (a plate sliding in its own plane, as
    /// in Couette flow; in a periodic domain such a plate is exactly at rest in shape).
    #[serde(default)]
    pub velocity: [f64; 3],
}

#[derive(Deserialize, JsonSchema, Debug, Clone)]
#[serde(deny_unknown_fields)]
pub struct MeshWallSpec {
    /// Path of the OBJ file, relative to the scene file.
    pub path: String,
    /// Uniform scale applied to the mesh's vertices (dimensionless).
    #[serde(default = "default_scale")]
    pub scale: f64,
    /// Translation applied after scaling (m).
    #[serde(default)]
    pub translation: [f64; 3],
}

fn default_scale() -> f64 {
    1.0
}

/// Deserialize a value at `path`, keeping the path of any error inside it.
pub(crate) fn typed<T: DeserializeOwned>(v: &Value, path: &str) -> Result<T, SceneError> {
    serde_path_to_error::deserialize(v.clone()).map_err(|e| {
        let inner = e.path().to_string();
        let inner = if inner == "." { String::new() } else { inner };
        SceneError::at(join(path, &inner), e.into_inner().to_string())
    })
}

/// Parse scene text (JSON) into a [`Scene`], with path-naming errors.
pub fn parse(text: &str) -> Result<Scene, SceneError> {
    crate::strict::check(text)?;
    let de = &mut serde_json::Deserializer::from_str(text);
    let scene: Scene = serde_path_to_error::deserialize(de).map_err(|e| {
        let path = e.path().to_string();
        let path = if path == "." { String::new() } else { path };
        let inner = e.into_inner();
        let message = if inner.is_syntax() || inner.is_eof() {
            format!("not valid JSON: {inner}")
        } else {
            inner.to_string()
        };
        SceneError::at(path, message)
    })?;
    Ok(scene)
}

pub(crate) fn kind(v: &Value) -> String {
    match v {
        Value::Null => "null".into(),
        Value::Bool(b) => b.to_string(),
        Value::Number(n) => n.to_string(),
        Value::String(s) => format!("\"{s}\""),
        Value::Array(_) => "an array".into(),
        Value::Object(_) => "an object".into(),
    }
}

use crate::blocks::quoted;

/// A material as a scene gives it: its rest density, XSPH coefficient and the methods of its
/// slots with their checked parameters.
pub struct MaterialBlock {
    pub density: f64,
    pub xsph: f64,
    pub methods: Vec<(&'static MaterialMethod, Args)>,
}

/// The keys of a material that are not slots.
const MATERIAL_KEYS: [&str; 2] = ["density", "xsph"];

/// Read the material at `path`: `density`, `xsph` and one method block per slot it names.
pub fn material(v: &Value, path: &str) -> Result<MaterialBlock, SceneError> {
    let Some(obj) = v.as_object() else {
        return Err(SceneError::at(
            path,
            format!("invalid type: {}, expected a material object", kind(v)),
        ));
    };
    let slots = methods::slots();
    let number = |key: &str| -> Result<Option<f64>, SceneError> {
        match obj.get(key) {
            None => Ok(None),
            Some(Value::Number(n)) => Ok(n.as_f64()),
            Some(other) => Err(SceneError::at(
                join(path, key),
                format!("invalid type: {}, expected f64", kind(other)),
            )),
        }
    };
    let mut block = MaterialBlock {
        density: number("density")?
            .ok_or_else(|| SceneError::at(path, "missing field `density`"))?,
        xsph: number("xsph")?.unwrap_or(0.0),
        methods: Vec::new(),
    };
    for (key, value) in obj {
        if MATERIAL_KEYS.contains(&key.as_str()) {
            continue;
        }
        let Some(slot) = slots.iter().find(|s| s.key == key) else {
            let names: Vec<&str> = MATERIAL_KEYS
                .iter()
                .copied()
                .chain(slots.iter().map(|s| s.key))
                .collect();
            return Err(SceneError::at(
                join(path, key),
                format!("unknown field `{key}`, expected one of {}", quoted(&names)),
            ));
        };
        block
            .methods
            .push(crate::blocks::slot(value, slot, &join(path, key))?);
    }
    // Slots in registration order, whatever the order of the keys.
    block
        .methods
        .sort_by_key(|(m, _)| slots.iter().position(|s| s.key == m.slot.key));
    Ok(block)
}

/// The JSON Schema of a parameter.
fn param_schema(p: &Param) -> Value {
    let doc = format!("{} {}", p.doc, p.unit_text());
    match p.kind {
        Kind::Real { range, .. } | Kind::Derived { range } => {
            let mut o = json!({
                "description": format!("{doc}, {}.", range.describe()),
                "type": "number"
            });
            if range.min.is_finite() {
                let key = if range.min_closed {
                    "minimum"
                } else {
                    "exclusiveMinimum"
                };
                o[key] = json!(range.min);
            }
            if range.max.is_finite() {
                let key = if range.max_closed {
                    "maximum"
                } else {
                    "exclusiveMaximum"
                };
                o[key] = json!(range.max);
            }
            if let Kind::Real {
                default: Some(d), ..
            } = p.kind
            {
                o["default"] = json!(d);
            }
            o
        }
        Kind::Count { default, min } => json!({
            "description": doc, "type": "integer", "minimum": min, "default": default
        }),
        Kind::Flag { default } => {
            json!({ "description": doc, "type": "boolean", "default": default })
        }
        Kind::Choice { options, default } => json!({
            "description": doc, "type": "string", "enum": options, "default": default
        }),
        Kind::Vector { default } => {
            let mut o = json!({
                "description": format!("{doc}, [x, y, z]."),
                "type": "array",
                "items": { "type": "number" },
                "minItems": 3,
                "maxItems": 3
            });
            if let Some(d) = default {
                o["default"] = json!(d);
            }
            o
        }
        Kind::Retired { .. } => json!({}),
    }
}

/// The JSON Schema of a method block: `method` is its name, the rest its parameters.
fn method_schema(spec: &MethodSpec) -> Value {
    let mut properties = serde_json::Map::new();
    properties.insert(
        "method".into(),
        json!({ "type": "string", "const": spec.name }),
    );
    let mut required = vec![json!("method")];
    for p in spec.params.iter().filter(|p| p.is_current()) {
        properties.insert(p.key.into(), param_schema(p));
        if matches!(
            p.kind,
            Kind::Real { default: None, .. } | Kind::Vector { default: None }
        ) {
            required.push(json!(p.key));
        }
    }
    json!({
        "description": spec.doc,
        "type": "object",
        "properties": properties,
        "additionalProperties": false,
        "required": required,
    })
}

/// The schema of a slot: one of its methods.
fn slot_schema(slot: &SlotSpec) -> Value {
    let methods: Vec<Value> = methods::slot_methods(slot.key)
        .map(|m| method_schema(m.spec))
        .collect();
    json!({ "description": slot.doc, "oneOf": methods })
}

fn schema(v: Value) -> Schema {
    Schema::try_from(v).unwrap_or_default()
}

/// The schema of a material, from the registered slots.
pub struct MaterialSchema;

impl JsonSchema for MaterialSchema {
    fn schema_name() -> Cow<'static, str> {
        "Material".into()
    }

    fn json_schema(_: &mut SchemaGenerator) -> Schema {
        let mut properties = serde_json::Map::new();
        properties.insert(
            "density".into(),
            json!({
                "description": "Rest density ρ₀ (kg/m³), in (0, 1e5].",
                "type": "number", "exclusiveMinimum": 0, "maximum": 1e5
            }),
        );
        properties.insert(
            "xsph".into(),
            json!({
                "description": "XSPH velocity smoothing coefficient (dimensionless, 0 = off; 0.01–0.05 typical).",
                "type": "number", "default": 0.0
            }),
        );
        for slot in methods::slots() {
            properties.insert(slot.key.into(), slot_schema(slot));
        }
        schema(json!({
            "description": "A material.",
            "type": "object",
            "properties": properties,
            "additionalProperties": false,
            "required": ["density"],
        }))
    }
}

/// The schema of the pressure solver block, from the registered solvers.
pub struct PressureSchema;

impl JsonSchema for PressureSchema {
    fn schema_name() -> Cow<'static, str> {
        "Pressure".into()
    }

    fn json_schema(_: &mut SchemaGenerator) -> Schema {
        let methods: Vec<Value> = methods::PRESSURE
            .iter()
            .map(|m| method_schema(m.spec))
            .collect();
        schema(json!({ "description": "Pressure solver.", "oneOf": methods }))
    }
}

/// The schema of an output attribute: the particles' fields and the methods'.
pub struct AttributeSchema;

impl JsonSchema for AttributeSchema {
    fn schema_name() -> Cow<'static, str> {
        "Attribute".into()
    }

    fn json_schema(_: &mut SchemaGenerator) -> Schema {
        let fields: Vec<Value> = methods::fields()
            .iter()
            .map(|f| {
                let unit = match f.unit {
                    "1" => String::new(),
                    u => format!(" ({u})"),
                };
                json!({ "description": format!("{}{unit}", f.doc), "type": "string", "const": f.name })
            })
            .collect();
        schema(json!({ "oneOf": fields }))
    }
}
