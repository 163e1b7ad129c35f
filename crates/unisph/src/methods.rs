//! The registration list: every method a scene can name, in the order the step runs their stages
//! (within a kind of stage, an earlier entry runs first). A new method is its own file and one
//! line here.

use crate::elasticity::{peer2018, solenthaler2007, von_mises};
use crate::ferro::huang2019;
use crate::field::{FieldSpec, PARTICLE_FIELDS};
use crate::granular::drucker_prager;
use crate::pressure::{dfsph, iisph, wcsph, PressureMethod};
use crate::report::{CountSpec, ReportSpec};
use crate::stage::{MaterialMethod, SlotSpec};
use crate::viscosity::{peer2015, standard, takahashi2015, weiler2018};

#[path = "surface_tension/akinci2013.rs"]
pub mod akinci2013;

/// The pressure solvers (`simulation.pressure.method`).
pub static PRESSURE: &[&PressureMethod] = &[&wcsph::METHOD, &dfsph::METHOD, &iisph::METHOD];

/// The methods of a material's slots (`materials.<name>.<slot>.method`).
pub static MATERIAL: &[&MaterialMethod] = &[
    &standard::NONE_METHOD,
    &standard::STANDARD_METHOD,
    &standard::MULLER2003_METHOD,
    &weiler2018::METHOD,
    &takahashi2015::METHOD,
    &peer2015::METHOD,
    &peer2018::METHOD,
    &solenthaler2007::METHOD,
    &von_mises::METHOD,
    &drucker_prager::METHOD,
    &akinci2013::METHOD,
    &huang2019::METHOD,
];

/// The counts the built-in stages report (the contact guard of solid scenes).
pub static COUNTS: &[CountSpec] = &[crate::contact::CONTACTS];

/// The pressure solver called `name`.
pub fn pressure(name: &str) -> Option<&'static PressureMethod> {
    PRESSURE.iter().copied().find(|m| m.spec.name == name)
}

/// The slots of a material, in the order their first method is registered.
pub fn slots() -> Vec<&'static SlotSpec> {
    let mut out: Vec<&'static SlotSpec> = Vec::new();
    for m in MATERIAL {
        if !out.iter().any(|s| s.key == m.slot.key) {
            out.push(m.slot);
        }
    }
    out
}

/// The methods of slot `key`.
pub fn slot_methods(key: &str) -> impl Iterator<Item = &'static MaterialMethod> + '_ {
    MATERIAL.iter().copied().filter(move |m| m.slot.key == key)
}

/// The rank of a material method's stage in the pipeline: its place in `MATERIAL`, after
/// gravity (rank 0).
pub fn rank(method: &MaterialMethod) -> u32 {
    let (slot, name) = (method.slot.key, method.spec.name);
    MATERIAL
        .iter()
        .position(|m| m.slot.key == slot && m.spec.name == name)
        .map_or(u32::MAX / 2, |i| i as u32 + 1)
}

/// Every solve any method reports, each key once.
pub fn reports() -> Vec<&'static ReportSpec> {
    let mut out: Vec<&'static ReportSpec> = Vec::new();
    let all = PRESSURE
        .iter()
        .flat_map(|m| m.reports)
        .chain(MATERIAL.iter().flat_map(|m| m.reports));
    for r in all {
        if !out.iter().any(|o| o.key == r.key) {
            out.push(r);
        }
    }
    out
}

/// Every field a frame can carry: the particles', then the methods'.
pub fn fields() -> Vec<&'static FieldSpec> {
    let mut out: Vec<&'static FieldSpec> = PARTICLE_FIELDS.iter().collect();
    let pressure = PRESSURE.iter().flat_map(|m| m.fields);
    for f in pressure.chain(MATERIAL.iter().flat_map(|m| m.fields)) {
        if !out.iter().any(|o| o.name == f.name) {
            out.push(f);
        }
    }
    out
}

/// Which method writes field `name`: what it is ("pressure solver", or its material slot) and
/// its name. None for the particles' own fields and unknown names.
pub fn field_owner(name: &str) -> Option<(&'static str, &'static str)> {
    let writes = |fields: &[FieldSpec]| fields.iter().any(|f| f.name == name);
    if let Some(m) = PRESSURE.iter().find(|m| writes(m.fields)) {
        return Some(("pressure solver", m.spec.name));
    }
    MATERIAL
        .iter()
        .find(|m| writes(m.fields))
        .map(|m| (m.slot.key, m.spec.name))
}
