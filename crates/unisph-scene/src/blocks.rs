//! Method blocks (`{"method": "weiler2018", ...}`) read through the methods' own declarations
//! (`unisph::params`, listed in `unisph::methods`): the tag picks the method, the rest is checked
//! against its parameters, and every refusal names its JSON path. Nothing here knows a method.

use serde_json::{Map, Value};

use unisph::methods;
use unisph::params::{Args, MethodSpec, ParamError, RawValue};
use unisph::pressure::PressureMethod;
use unisph::stage::{MaterialMethod, SlotSpec};

use crate::error::{join, SceneError};
use crate::schema::kind;

/// A method block's object and its `method` name.
fn tagged<'a>(
    v: &'a Value,
    path: &str,
    names: &[&str],
) -> Result<(&'a Map<String, Value>, &'a str), SceneError> {
    let Some(obj) = v.as_object() else {
        return Err(SceneError::at(
            path,
            format!(
                "expected an object with a \"method\" field, found {}",
                kind(v)
            ),
        ));
    };
    match obj.get("method") {
        Some(Value::String(s)) => Ok((obj, s.as_str())),
        Some(other) => Err(SceneError::at(
            join(path, "method"),
            format!("expected a string, found {}", kind(other)),
        )),
        None => Err(SceneError::at(
            path,
            format!("missing field `method` (one of {})", quoted(names)),
        )),
    }
}

/// The unknown-method refusal.
fn unknown(path: &str, name: &str, names: &[&str]) -> SceneError {
    SceneError::at(
        join(path, "method"),
        format!("unknown method `{name}`, expected one of {}", quoted(names)),
    )
}

/// Check the block's parameters (all but `method`) against `spec`.
pub(crate) fn args(
    obj: &Map<String, Value>,
    spec: &'static MethodSpec,
    path: &str,
) -> Result<Args, SceneError> {
    let given: Vec<(String, RawValue)> = obj
        .iter()
        .filter(|(k, _)| k.as_str() != "method")
        .map(|(k, v)| {
            let raw = match v {
                Value::Number(n) => n
                    .as_f64()
                    .map_or(RawValue::Other(kind(v)), RawValue::Number),
                Value::Bool(b) => RawValue::Bool(*b),
                Value::String(t) => RawValue::Text(t.clone()),
                Value::Array(a) if a.iter().all(Value::is_number) => {
                    RawValue::Numbers(a.iter().map(|x| x.as_f64().unwrap_or(f64::NAN)).collect())
                }
                other => RawValue::Other(kind(other)),
            };
            (k.clone(), raw)
        })
        .collect();
    Args::check(spec, &given).map_err(|e| at(path, e))
}

/// A parameter refusal at its JSON path under `path`.
pub(crate) fn at(path: &str, e: ParamError) -> SceneError {
    match e.key {
        Some(k) => SceneError::at(join(path, &k), e.message),
        None => SceneError::at(path, e.message),
    }
}

/// The pressure solver block at `path`: its method and checked parameters.
pub(crate) fn pressure(
    v: &Value,
    path: &str,
) -> Result<(&'static PressureMethod, Args), SceneError> {
    let names: Vec<&str> = methods::PRESSURE.iter().map(|m| m.spec.name).collect();
    let (obj, name) = tagged(v, path, &names)?;
    let method = methods::pressure(name).ok_or_else(|| unknown(path, name, &names))?;
    Ok((method, args(obj, method.spec, path)?))
}

/// A material's slot block at `path`: its method and checked parameters.
pub(crate) fn slot(
    v: &Value,
    slot: &SlotSpec,
    path: &str,
) -> Result<(&'static MaterialMethod, Args), SceneError> {
    let names: Vec<&str> = methods::slot_methods(slot.key)
        .map(|m| m.spec.name)
        .collect();
    let (obj, name) = tagged(v, path, &names)?;
    let method = methods::slot_methods(slot.key)
        .find(|m| m.spec.name == name)
        .ok_or_else(|| unknown(path, name, &names))?;
    Ok((method, args(obj, method.spec, path)?))
}

pub(crate) fn quoted(names: &[&str]) -> String {
    names
        .iter()
        .map(|n| format!("`{n}`"))
        .collect::<Vec<_>>()
        .join(", ")
}
