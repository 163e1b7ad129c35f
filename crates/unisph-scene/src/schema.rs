//! The scene schema. Every number is SI; each field says its unit.
//!
//! Method blocks (`"pressure": {"method": "wcsph", ...}`) and objects (`{"type": "fluid_block", ...}`)
//! are picked by name. They are read in two stages, first as JSON values and then by their tag, so
//! that an error deep inside one still names its full JSON path.

use std::collections::BTreeMap;

use schemars::JsonSchema;
use serde::de::DeserializeOwned;
use serde::Deserialize;
use serde_json::Value;

use crate::error::{join, SceneError};

/// A unisph scene.
#[derive(Deserialize, JsonSchema, Debug, Clone)]
#[serde(deny_unknown_fields)]
pub struct Scene {
    /// Solver settings.
    pub simulation: Simulation,
    /// Materials by name; objects refer to them.
    pub materials: BTreeMap<String, Material>,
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
    #[schemars(with = "Pressure")]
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

/// A material.
#[derive(Deserialize, JsonSchema, Debug, Clone)]
#[serde(deny_unknown_fields)]
pub struct Material {
    /// Rest density ρ₀ (kg/m³).
    pub density: f64,
    /// Viscosity model, picked by `method`. Default none.
    #[serde(default)]
    #[schemars(with = "Option<Viscosity>")]
    pub viscosity: Option<Value>,
    /// XSPH velocity smoothing coefficient (dimensionless, 0 = off; 0.01–0.05 typical).
    #[serde(default)]
    pub xsph: f64,
    /// Makes the material an elastic solid, picked by `method`; its particles come from
    /// `elastic_block` and `elastic_mesh` objects. Default none (a fluid).
    #[serde(default)]
    #[schemars(with = "Option<Elasticity>")]
    pub elasticity: Option<Value>,
}

/// Output per frame.
#[derive(Deserialize, JsonSchema, Debug, Clone)]
#[serde(deny_unknown_fields)]
pub struct Output {
    /// File formats: `vtu` (binary VTK unstructured grid + a `.pvd` series, for ParaView) and/or
    /// `ply` (binary little-endian, for Blender and Houdini).
    #[serde(default = "default_formats")]
    pub formats: Vec<Format>,
    /// Per-particle attributes written beside the positions.
    #[serde(default = "default_attributes")]
    pub attributes: Vec<Attribute>,
}

impl Default for Output {
    fn default() -> Self {
        Self {
            formats: default_formats(),
            attributes: default_attributes(),
        }
    }
}

fn default_formats() -> Vec<Format> {
    vec![Format::Vtu]
}
fn default_attributes() -> Vec<Attribute> {
    vec![
        Attribute::Velocity,
        Attribute::Density,
        Attribute::Pressure,
        Attribute::Material,
    ]
}

#[derive(Deserialize, JsonSchema, Debug, Clone, Copy, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum Format {
    Vtu,
    Ply,
}

#[derive(Deserialize, JsonSchema, Debug, Clone, Copy, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum Attribute {
    /// Velocity (m/s), 3 components.
    Velocity,
    /// Density (kg/m³).
    Density,
    /// Pressure (Pa).
    Pressure,
    /// Material index (the materials' order in the scene, sorted by name).
    Material,
    /// Particle id: its index at creation, stable across frames.
    Id,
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
    /// Pressure solver.
    Pressure, "method", {
        /// Weakly compressible SPH (Becker & Teschner 2007), Tait equation of state.
        "wcsph" => Wcsph(WcsphSpec),
        /// Divergence-free SPH (Bender & Koschier 2015/2017): a divergence-free and a
        /// constant-density solve per step.
        "dfsph" => Dfsph(DfsphSpec),
        /// Implicit incompressible SPH (Ihmsen et al. 2014), relaxed Jacobi.
        "iisph" => Iisph(IisphSpec),
    }
);

/// DFSPH parameters.
#[derive(Deserialize, JsonSchema, Debug, Clone)]
#[serde(deny_unknown_fields)]
pub struct DfsphSpec {
    /// Largest mean compression after the density solve, in percent of the rest density
    /// (SPlisHSPlasH `maxError`). Every material must meet it.
    #[serde(default = "default_density_error")]
    pub max_density_error: f64,
    /// Largest mean compression rate after the divergence solve, in percent of the rest density
    /// per second. 100 %/s equals SPlisHSPlasH's default `maxErrorV` = 0.1 % per step at Δt = 1 ms.
    #[serde(default = "default_divergence_error")]
    pub max_divergence_error: f64,
    /// Fewest Jacobi iterations of the density solve.
    #[serde(default = "default_min_iterations")]
    pub min_iterations: u32,
    /// Most Jacobi iterations of the density solve.
    #[serde(default = "default_max_iterations")]
    pub max_iterations: u32,
    /// Fewest iterations of the divergence solve.
    #[serde(default = "default_divergence_min_iterations")]
    pub divergence_min_iterations: u32,
    /// Most iterations of the divergence solve.
    #[serde(default = "default_max_iterations")]
    pub divergence_max_iterations: u32,
    /// Run the divergence-free solve.
    #[serde(default = "yes")]
    pub divergence_solve: bool,
    /// Start each solve from the last step's solution.
    #[serde(default = "yes")]
    pub warm_start: bool,
    /// Relaxation ω of the one-sided Jacobi update, in (0, 1.5]. 1 as in SPlisHSPlasH; above 1
    /// converges in fewer iterations but leaves the fluid slightly over-pressured (livelier).
    #[serde(default = "one")]
    pub omega: f64,
}

fn one() -> f64 {
    1.0
}

/// IISPH parameters.
#[derive(Deserialize, JsonSchema, Debug, Clone)]
#[serde(deny_unknown_fields)]
pub struct IisphSpec {
    /// Largest mean compression, in percent of the rest density. Every material must meet it.
    #[serde(default = "default_density_error")]
    pub max_density_error: f64,
    /// Fewest relaxed-Jacobi iterations.
    #[serde(default = "default_min_iterations")]
    pub min_iterations: u32,
    /// Most relaxed-Jacobi iterations.
    #[serde(default = "default_max_iterations")]
    pub max_iterations: u32,
    /// Relaxation ω of the Jacobi update, in (0, 1] (0.5 in the paper).
    #[serde(default = "default_omega")]
    pub omega: f64,
    /// Start from half of the last step's pressure, as in the paper.
    #[serde(default = "yes")]
    pub warm_start: bool,
}

fn default_density_error() -> f64 {
    0.01
}
fn default_divergence_error() -> f64 {
    100.0
}
fn default_min_iterations() -> u32 {
    2
}
fn default_divergence_min_iterations() -> u32 {
    1
}
fn default_max_iterations() -> u32 {
    100
}
fn default_omega() -> f64 {
    0.5
}
fn yes() -> bool {
    true
}

/// WCSPH parameters.
#[derive(Deserialize, JsonSchema, Debug, Clone)]
#[serde(deny_unknown_fields)]
pub struct WcsphSpec {
    /// Numerical speed of sound c_s (m/s). Default 10 × (√(2 |g| H) + max initial speed), H the
    /// fluid's initial height along gravity, which keeps density errors near 1 %.
    #[serde(default)]
    pub speed_of_sound: Option<f64>,
    /// Tait exponent γ (dimensionless).
    #[serde(default = "default_exponent")]
    pub exponent: f64,
}

fn default_exponent() -> f64 {
    7.0
}

tagged!(
    /// Viscosity model.
    Viscosity, "method", {
        /// No explicit viscosity.
        "none" => None(NoParams),
        /// Morris-type Laplacian (SPlisHSPlasH "standard"), momentum-conserving.
        "standard" => Standard(StandardSpec),
        /// Müller et al. 2003 viscosity-kernel Laplacian.
        "muller2003" => Muller2003(Muller2003Spec),
        /// Weiler et al. 2018: the standard Laplacian solved implicitly (CG, block Jacobi); for
        /// high viscosity, with no time-step limit of its own.
        "weiler2018" => Weiler2018(Weiler2018Spec),
        /// Takahashi et al. 2015: the viscous stress of the velocity gradient solved implicitly
        /// (CG, two neighbour passes per product); no time-step limit of its own.
        "takahashi2015" => Takahashi2015(Takahashi2015Spec),
        /// Peer et al. 2015: removes a fraction of the shear per step (CG); not a Newtonian
        /// viscosity, and its parameter is dimensionless.
        "peer2015" => Peer2015(Peer2015Spec),
    }
);

#[derive(Deserialize, JsonSchema, Debug, Clone)]
#[serde(deny_unknown_fields)]
pub struct Peer2015Spec {
    /// ξ, the fraction of the shear removed per step (dimensionless, in [0, 1]; 1 = as viscous
    /// as the method goes). The method has no viscosity coefficient: ξ is not a viscosity in
    /// Pa·s, and its effect depends on the step size.
    pub shear_reduction: f64,
    /// CG stops when the residual is below this fraction of the right-hand side
    /// (dimensionless, in (0, 1)).
    #[serde(default = "default_viscosity_tolerance")]
    pub tolerance: f64,
    /// Most CG iterations per step.
    #[serde(default = "default_max_iterations")]
    pub max_iterations: u32,
}

#[derive(Deserialize, JsonSchema, Debug, Clone)]
#[serde(deny_unknown_fields)]
pub struct Takahashi2015Spec {
    /// Dynamic viscosity μ (Pa·s), ≥ 0.
    pub dynamic_viscosity: f64,
    /// Walls hold the fluid at their surface velocity (no slip); false = free slip.
    #[serde(default = "default_true")]
    pub no_slip: bool,
    /// CG stops when the residual is below this fraction of the right-hand side M v*
    /// (dimensionless, in (0, 1)).
    #[serde(default = "default_viscosity_tolerance")]
    pub tolerance: f64,
    /// Most CG iterations per step.
    #[serde(default = "default_max_iterations")]
    pub max_iterations: u32,
}

fn default_true() -> bool {
    true
}

#[derive(Deserialize, JsonSchema, Debug, Clone)]
#[serde(deny_unknown_fields)]
pub struct Weiler2018Spec {
    /// Dynamic viscosity μ (Pa·s), ≥ 0; water 1e-3, honey 2–10, pitch ≫ 1e3.
    pub dynamic_viscosity: f64,
    /// Dynamic viscosity against walls μ_b (Pa·s), ≥ 0; 0 = free slip.
    #[serde(default)]
    pub boundary_viscosity: f64,
    /// CG stops when the residual is below this fraction of the right-hand side M v*
    /// (dimensionless, in (0, 1)).
    #[serde(default = "default_viscosity_tolerance")]
    pub tolerance: f64,
    /// Most CG iterations per step.
    #[serde(default = "default_max_iterations")]
    pub max_iterations: u32,
}

fn default_viscosity_tolerance() -> f64 {
    1e-3
}

#[derive(Deserialize, JsonSchema, Debug, Clone)]
#[serde(deny_unknown_fields)]
pub struct NoParams {}

#[derive(Deserialize, JsonSchema, Debug, Clone)]
#[serde(deny_unknown_fields)]
pub struct StandardSpec {
    /// Dynamic viscosity μ (Pa·s), ≥ 0; water 1e-3. (Every viscosity in a scene is dynamic;
    /// the kinematic ν = μ/ρ₀ is derived.)
    pub dynamic_viscosity: f64,
    /// Dynamic viscosity against walls μ_b (Pa·s), ≥ 0; 0 = free slip.
    #[serde(default)]
    pub boundary_viscosity: f64,
}

#[derive(Deserialize, JsonSchema, Debug, Clone)]
#[serde(deny_unknown_fields)]
pub struct Muller2003Spec {
    /// Dynamic viscosity μ (Pa·s), ≥ 0.
    pub dynamic_viscosity: f64,
}

tagged!(
    /// Elasticity model of a solid material.
    Elasticity, "method", {
        /// Peer, Gissler, Band & Teschner 2018: implicit corotated linear elasticity, solved by CG each
        /// step; stable at the pressure solver's time step.
        "peer2018" => Peer2018(Peer2018Spec),
        /// Solenthaler et al. 2007: explicit Green–St-Venant elasticity; limits the time step to
        /// cfl · d / c_p (c_p the P-wave speed). The baseline.
        "solenthaler2007" => Solenthaler2007(Solenthaler2007Spec),
    }
);

#[derive(Deserialize, JsonSchema, Debug, Clone)]
#[serde(deny_unknown_fields)]
pub struct Peer2018Spec {
    /// Young's modulus E (Pa), > 0. Rubber 1e5–1e7.
    pub youngs_modulus: f64,
    /// Poisson ratio ν (dimensionless), in (−1, 0.5). The pressure solve keeps the volume, so
    /// values near 0.5 are not needed for incompressible solids.
    #[serde(default = "default_poisson")]
    pub poisson_ratio: f64,
    /// Zero-energy-mode (hourglass) stiffness α (dimensionless, Ganzenmüller 2015 without his
    /// factor ½, as in SPlisHSPlasH), ≥ 0; 0 = off.
    #[serde(default = "default_alpha")]
    pub zero_energy_stiffness: f64,
    /// CG stops when the residual is below this fraction of the right-hand side (dimensionless).
    #[serde(default = "default_cg_tolerance")]
    pub tolerance: f64,
    /// Most CG iterations per step.
    #[serde(default = "default_max_iterations")]
    pub max_iterations: u32,
    /// Precondition the CG with its 3×3 diagonal blocks (block Jacobi).
    #[serde(default = "yes")]
    pub preconditioner: bool,
    /// Extract per-particle rotations (the corotated formulation). Off, the model is plain
    /// linear elasticity, which deforms under rotation: for demonstrations only.
    #[serde(default = "yes")]
    pub rotation_extraction: bool,
}

#[derive(Deserialize, JsonSchema, Debug, Clone)]
#[serde(deny_unknown_fields)]
pub struct Solenthaler2007Spec {
    /// Young's modulus E (Pa), > 0.
    pub youngs_modulus: f64,
    /// Poisson ratio ν (dimensionless), in (−1, 0.5).
    #[serde(default = "default_poisson")]
    pub poisson_ratio: f64,
    /// Zero-energy-mode (hourglass) stiffness α (dimensionless), ≥ 0; 0 = off.
    #[serde(default)]
    pub zero_energy_stiffness: f64,
}

fn default_poisson() -> f64 {
    0.3
}
fn default_alpha() -> f64 {
    0.1
}
fn default_cg_tolerance() -> f64 {
    1e-4
}

tagged!(
    /// A scene object.
    Object, "type", {
        /// A box filled with fluid on a cubic lattice of spacing d.
        "fluid_block" => FluidBlock(FluidBlockSpec),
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
    }
);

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

fn quoted(names: &[&str]) -> String {
    names
        .iter()
        .map(|n| format!("`{n}`"))
        .collect::<Vec<_>>()
        .join(", ")
}
