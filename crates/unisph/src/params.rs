//! Method parameters, declared once: name, unit, meaning, default and range.
//!
//! Every method states its parameters as a table of [`Param`]s beside its equations (its
//! [`MethodSpec`]). Scene readers turn whatever they read into [`RawValue`]s and hand them to
//! [`Args::check`], which refuses unknown names, wrong types and values out of range with a
//! message that names the parameter, and fills in the defaults; the method then builds itself
//! from the checked [`Args`]. The JSON Schema and the documentation are generated from the same
//! tables (`unisph-scene`), so a parameter cannot be documented one way and checked another.

/// One parameter of a method.
#[derive(Clone, Copy, Debug)]
pub struct Param {
    /// Its key in a scene file.
    pub key: &'static str,
    /// SI unit ("Pa·s", "m/s", "%", "1" for dimensionless).
    pub unit: &'static str,
    /// What it is, in the paper's words.
    pub doc: &'static str,
    pub kind: Kind,
    /// How a value is named in a refusal ("a number", "a fraction", "a Young's modulus").
    pub noun: &'static str,
}

/// The type, default and range of a parameter.
#[derive(Clone, Copy, Debug)]
pub enum Kind {
    /// A real number in `range`; `default` None: the scene must give it.
    Real { default: Option<f64>, range: Range },
    /// A real number in `range` that may be left out, in which case the method derives it.
    Derived { range: Range },
    /// A whole number ≥ `min`.
    Count { default: u32, min: u32 },
    /// true or false.
    Flag { default: bool },
    /// One of the names in `options`.
    Choice {
        options: &'static [&'static str],
        default: &'static str,
    },
    /// Three finite real numbers, [x, y, z] (a vector in world axes); `default` None: the scene
    /// must give it.
    Vector { default: Option<[f64; 3]> },
    /// A key older scenes used: refused with this message, left out of the schema.
    Retired { message: &'static str },
}

/// An interval of the real line, each end open or closed (ends may be infinite).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Range {
    pub min: f64,
    pub min_closed: bool,
    pub max: f64,
    pub max_closed: bool,
}

impl Range {
    /// (0, ∞).
    pub const POSITIVE: Range = Range::open_closed(0.0, f64::INFINITY);
    /// [0, ∞).
    pub const NON_NEGATIVE: Range = Range::closed(0.0, f64::INFINITY);
    /// (0, 1): a relative tolerance.
    pub const TOLERANCE: Range = Range::open(0.0, 1.0);
    /// (0, 100]: a percentage tolerance.
    pub const PERCENT: Range = Range::open_closed(0.0, 100.0);
    /// [0, 1].
    pub const UNIT: Range = Range::closed(0.0, 1.0);

    pub const fn closed(min: f64, max: f64) -> Self {
        Self {
            min,
            min_closed: true,
            max,
            max_closed: true,
        }
    }

    pub const fn open(min: f64, max: f64) -> Self {
        Self {
            min,
            min_closed: false,
            max,
            max_closed: false,
        }
    }

    pub const fn open_closed(min: f64, max: f64) -> Self {
        Self {
            min,
            min_closed: false,
            max,
            max_closed: true,
        }
    }

    pub fn contains(&self, v: f64) -> bool {
        let above = if self.min_closed {
            v >= self.min
        } else {
            v > self.min
        };
        let below = if self.max_closed {
            v <= self.max
        } else {
            v < self.max
        };
        v.is_finite() && above && below
    }

    /// "> 0", "≥ 0" for half-lines, "in (0, 1]" otherwise; minus signs as "−".
    pub fn describe(&self) -> String {
        let num = |x: f64| format!("{x}").replace('-', "−");
        if self.max.is_infinite() {
            let op = if self.min_closed { "≥" } else { ">" };
            return format!("{op} {}", num(self.min));
        }
        format!(
            "in {}{}, {}{}",
            if self.min_closed { "[" } else { "(" },
            num(self.min),
            num(self.max),
            if self.max_closed { "]" } else { ")" }
        )
    }
}

impl Param {
    /// A required real number (m, Pa, ...) in `range`.
    pub const fn real(
        key: &'static str,
        unit: &'static str,
        range: Range,
        doc: &'static str,
    ) -> Self {
        Self {
            key,
            unit,
            doc,
            kind: Kind::Real {
                default: None,
                range,
            },
            noun: "a number",
        }
    }

    /// A whole number of iterations (≥ `min`), `default` if left out.
    pub const fn count(key: &'static str, default: u32, min: u32, doc: &'static str) -> Self {
        Self {
            key,
            unit: "1",
            doc,
            kind: Kind::Count { default, min },
            noun: "a whole number",
        }
    }

    /// A switch, `default` if left out.
    pub const fn flag(key: &'static str, default: bool, doc: &'static str) -> Self {
        Self {
            key,
            unit: "1",
            doc,
            kind: Kind::Flag { default },
            noun: "true or false",
        }
    }

    /// One of `options` by name, `default` if left out.
    pub const fn choice(
        key: &'static str,
        options: &'static [&'static str],
        default: &'static str,
        doc: &'static str,
    ) -> Self {
        Self {
            key,
            unit: "1",
            doc,
            kind: Kind::Choice { options, default },
            noun: "a name",
        }
    }

    /// A required vector [x, y, z] in `unit` (each component finite).
    pub const fn vector(key: &'static str, unit: &'static str, doc: &'static str) -> Self {
        Self {
            key,
            unit,
            doc,
            kind: Kind::Vector { default: None },
            noun: "three numbers [x, y, z]",
        }
    }

    /// The same vector parameter with a default.
    pub const fn default_vector(mut self, value: [f64; 3]) -> Self {
        if let Kind::Vector { .. } = self.kind {
            self.kind = Kind::Vector {
                default: Some(value),
            };
        }
        self
    }

    /// A key that is no longer read, refused with `message`.
    pub const fn retired(key: &'static str, message: &'static str) -> Self {
        Self {
            key,
            unit: "1",
            doc: message,
            kind: Kind::Retired { message },
            noun: "",
        }
    }

    /// Whether scenes may give it (not a retired key).
    pub fn is_current(&self) -> bool {
        !matches!(self.kind, Kind::Retired { .. })
    }

    /// The same parameter with a default (a real one).
    pub const fn default(mut self, value: f64) -> Self {
        if let Kind::Real { range, .. } = self.kind {
            self.kind = Kind::Real {
                default: Some(value),
                range,
            };
        }
        self
    }

    /// The same real parameter, which may be left out for the method to derive.
    pub const fn derived(mut self) -> Self {
        if let Kind::Real { range, .. } = self.kind {
            self.kind = Kind::Derived { range };
        }
        self
    }

    /// The same parameter, named `noun` in refusals.
    pub const fn noun(mut self, noun: &'static str) -> Self {
        self.noun = noun;
        self
    }

    /// The unit as a schema text prints it: "(Pa·s)", or "(dimensionless)".
    pub fn unit_text(&self) -> String {
        match self.unit {
            "1" => "(dimensionless)".into(),
            u => format!("({u})"),
        }
    }

    /// Check `v` against the declaration: the value, or why it is refused.
    fn check(&self, v: &RawValue) -> Result<Value, String> {
        match (self.kind, v) {
            (Kind::Real { range, .. } | Kind::Derived { range }, RawValue::Number(x)) => {
                if range.contains(*x) {
                    Ok(Value::Real(*x))
                } else {
                    let unit = match self.unit {
                        "1" | "%" => String::new(),
                        u => format!(" {u}"),
                    };
                    let noun = if self.unit == "%" && self.noun == "a number" {
                        "a percentage"
                    } else {
                        self.noun
                    };
                    Err(format!(
                        "expected {noun} {}{unit}, found {x}",
                        range.describe()
                    ))
                }
            }
            (Kind::Count { min, .. }, RawValue::Number(x)) => {
                if x.fract() == 0.0 && *x >= min as f64 && *x <= u32::MAX as f64 {
                    Ok(Value::Count(*x as u32))
                } else if x.fract() != 0.0 || *x < 0.0 {
                    Err(format!("expected a whole number ≥ {min}, found {x}"))
                } else {
                    Err(format!("expected at least {min}, found {x}"))
                }
            }
            (Kind::Vector { .. }, RawValue::Numbers(v)) => {
                let unit = match self.unit {
                    "1" => String::new(),
                    u => format!(" in {u}"),
                };
                if v.len() != 3 {
                    return Err(format!(
                        "expected {}{unit}, found {} numbers",
                        self.noun,
                        v.len()
                    ));
                }
                match v.iter().position(|x| !x.is_finite()) {
                    Some(i) => Err(format!("expected finite numbers, found {} at [{i}]", v[i])),
                    None => Ok(Value::Vector([v[0], v[1], v[2]])),
                }
            }
            (Kind::Retired { message }, _) => Err(message.to_string()),
            (Kind::Flag { .. }, RawValue::Bool(b)) => Ok(Value::Flag(*b)),
            (Kind::Flag { .. }, other) => Err(format!(
                "invalid type: {}, expected true or false",
                other.describe()
            )),
            (Kind::Choice { options, .. }, RawValue::Text(t)) => {
                match options.iter().find(|&&o| o == t) {
                    Some(o) => Ok(Value::Choice(o)),
                    None => Err(format!(
                        "unknown {} `{t}`, expected {}",
                        self.key,
                        quoted(options)
                    )),
                }
            }
            (Kind::Choice { options, .. }, other) => Err(format!(
                "invalid type: {}, expected one of {}",
                other.describe(),
                quoted(options)
            )),
            (_, other) => Err(format!(
                "invalid type: {}, expected {}",
                other.describe(),
                match self.kind {
                    Kind::Count { .. } => "a whole number",
                    Kind::Vector { .. } => self.noun,
                    _ => "a number",
                }
            )),
        }
    }
}

/// "`a`, `b` or `c`".
fn quoted(options: &[&str]) -> String {
    let q: Vec<String> = options.iter().map(|o| format!("`{o}`")).collect();
    match q.split_last() {
        Some((last, rest)) if !rest.is_empty() => format!("{} or {last}", rest.join(", ")),
        _ => q.join(""),
    }
}

/// What a reader found for a parameter.
#[derive(Clone, Debug, PartialEq)]
pub enum RawValue {
    Number(f64),
    Bool(bool),
    Text(String),
    /// An array of numbers.
    Numbers(Vec<f64>),
    /// Anything else, described for the message ("a string \"fast\"", "an array").
    Other(String),
}

impl RawValue {
    fn describe(&self) -> String {
        match self {
            RawValue::Number(x) => format!("number {x}"),
            RawValue::Bool(b) => format!("boolean `{b}`"),
            RawValue::Text(t) => format!("string \"{t}\""),
            RawValue::Numbers(v) => format!("an array of {} numbers", v.len()),
            RawValue::Other(s) => s.clone(),
        }
    }
}

/// A checked parameter value.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Value {
    Real(f64),
    Count(u32),
    Flag(bool),
    Choice(&'static str),
    Vector([f64; 3]),
    /// A derived parameter that was left out.
    Absent,
}

/// A refused parameter: which (`key`, or None for the method block as a whole) and why.
#[derive(Clone, Debug, PartialEq)]
pub struct ParamError {
    pub key: Option<String>,
    pub message: String,
}

impl ParamError {
    /// A refusal of parameter `key`.
    pub fn at(key: &str, message: impl Into<String>) -> Self {
        Self {
            key: Some(key.to_string()),
            message: message.into(),
        }
    }

    /// A refusal of the block as a whole.
    pub fn block(message: impl Into<String>) -> Self {
        Self {
            key: None,
            message: message.into(),
        }
    }
}

/// A method as scenes name it: its name, what it is, and its parameters.
#[derive(Clone, Copy, Debug)]
pub struct MethodSpec {
    /// The value of `"method"` that picks it.
    pub name: &'static str,
    /// One sentence: the paper and what the method does.
    pub doc: &'static str,
    pub params: &'static [Param],
}

/// The checked parameters of one method block, every declared one present (defaults filled in).
#[derive(Clone, Debug)]
pub struct Args {
    spec: &'static MethodSpec,
    values: Vec<Value>,
}

impl Args {
    /// Check `given` (key, value) against `spec`: unknown keys, missing required parameters,
    /// wrong types and values out of range are refused, in the order given.
    pub fn check(
        spec: &'static MethodSpec,
        given: &[(String, RawValue)],
    ) -> Result<Self, ParamError> {
        let mut values: Vec<Option<Value>> = vec![None; spec.params.len()];
        for (key, raw) in given {
            let Some(i) = spec.params.iter().position(|p| p.key == key) else {
                let names: Vec<String> = std::iter::once("method")
                    .chain(spec.params.iter().filter(|p| p.is_current()).map(|p| p.key))
                    .map(|k| format!("`{k}`"))
                    .collect();
                return Err(ParamError::at(
                    key,
                    format!(
                        "unknown field `{key}`, expected one of {}",
                        names.join(", ")
                    ),
                ));
            };
            let value = spec.params[i]
                .check(raw)
                .map_err(|m| ParamError::at(key, m))?;
            values[i] = Some(value);
        }
        let mut out = Vec::with_capacity(values.len());
        for (p, v) in spec.params.iter().zip(values) {
            out.push(match (v, p.kind) {
                (Some(v), _) => v,
                (
                    None,
                    Kind::Real {
                        default: Some(d), ..
                    },
                ) => Value::Real(d),
                (None, Kind::Real { default: None, .. }) => {
                    return Err(ParamError::block(format!("missing field `{}`", p.key)))
                }
                (None, Kind::Derived { .. }) => Value::Absent,
                (None, Kind::Count { default, .. }) => Value::Count(default),
                (None, Kind::Flag { default }) => Value::Flag(default),
                (None, Kind::Choice { default, .. }) => Value::Choice(default),
                (
                    None,
                    Kind::Vector {
                        default: Some(d), ..
                    },
                ) => Value::Vector(d),
                (None, Kind::Vector { default: None }) => {
                    return Err(ParamError::block(format!("missing field `{}`", p.key)))
                }
                (None, Kind::Retired { .. }) => Value::Absent,
            });
        }
        Ok(Self { spec, values: out })
    }

    /// The defaults alone (every parameter must have one).
    pub fn defaults(spec: &'static MethodSpec) -> Result<Self, ParamError> {
        Self::check(spec, &[])
    }

    fn value(&self, key: &str) -> Value {
        let i = self.spec.params.iter().position(|p| p.key == key);
        // A method asking for a parameter it did not declare is a programming error, caught by
        // the debug builds of its tests; a release build reads it as absent.
        debug_assert!(
            i.is_some(),
            "{} declares no parameter `{key}`",
            self.spec.name
        );
        i.map_or(Value::Absent, |i| self.values[i])
    }

    /// A real parameter, in f64 as the scene gave it.
    pub fn real(&self, key: &str) -> f64 {
        match self.value(key) {
            Value::Real(x) => x,
            _ => f64::NAN,
        }
    }

    /// A derived real parameter: None if the scene left it out.
    pub fn optional(&self, key: &str) -> Option<f64> {
        match self.value(key) {
            Value::Real(x) => Some(x),
            _ => None,
        }
    }

    pub fn count(&self, key: &str) -> u32 {
        match self.value(key) {
            Value::Count(n) => n,
            _ => 0,
        }
    }

    pub fn flag(&self, key: &str) -> bool {
        matches!(self.value(key), Value::Flag(true))
    }

    /// A choice parameter's name ("" if it is not one).
    pub fn choice(&self, key: &str) -> &'static str {
        match self.value(key) {
            Value::Choice(c) => c,
            _ => "",
        }
    }

    /// A vector parameter [x, y, z] (NaN if it is not one).
    pub fn vector(&self, key: &str) -> [f64; 3] {
        match self.value(key) {
            Value::Vector(v) => v,
            _ => [f64::NAN; 3],
        }
    }

    /// `min_key` ≤ `max_key` and `max_key` ≥ 1: two iteration bounds that belong together.
    pub fn iterations(&self, min_key: &str, max_key: &str) -> Result<(u32, u32), ParamError> {
        let (min, max) = (self.count(min_key), self.count(max_key));
        if max == 0 || min > max {
            return Err(ParamError::at(
                max_key,
                format!("expected at least 1 and at least {min_key} ({min}), found {max}"),
            ));
        }
        Ok((min, max))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const PARAMS: &[Param] = &[
        Param::real("viscosity", "Pa·s", Range::NON_NEGATIVE, "μ"),
        Param::real("tolerance", "1", Range::TOLERANCE, "CG tolerance").default(1e-3),
        Param::real("error", "%", Range::PERCENT, "density error").default(0.01),
        Param::real("modulus", "Pa", Range::POSITIVE, "E")
            .default(1e5)
            .noun("a Young's modulus"),
        Param::real("speed", "m/s", Range::POSITIVE, "c_s").derived(),
        Param::count("min_iterations", 2, 0, "fewest"),
        Param::count("max_iterations", 100, 1, "most"),
        Param::flag("warm_start", true, "warm start"),
    ];
    const SPEC: MethodSpec = MethodSpec {
        name: "test",
        doc: "a test method",
        params: PARAMS,
    };

    fn given(pairs: &[(&str, RawValue)]) -> Vec<(String, RawValue)> {
        pairs
            .iter()
            .map(|(k, v)| (k.to_string(), v.clone()))
            .collect()
    }

    #[test]
    fn defaults_fill_in_and_given_values_are_kept() {
        let a = Args::check(&SPEC, &given(&[("viscosity", RawValue::Number(5.0))])).unwrap();
        assert_eq!(a.real("viscosity"), 5.0);
        assert_eq!(a.real("tolerance"), 1e-3);
        assert_eq!(a.optional("speed"), None);
        assert_eq!(
            (a.count("min_iterations"), a.count("max_iterations")),
            (2, 100)
        );
        assert!(a.flag("warm_start"));
        let b = Args::check(
            &SPEC,
            &given(&[
                ("viscosity", RawValue::Number(0.0)),
                ("speed", RawValue::Number(3.0)),
                ("warm_start", RawValue::Bool(false)),
            ]),
        )
        .unwrap();
        assert_eq!(b.optional("speed"), Some(3.0));
        assert!(!b.flag("warm_start"));
    }

    #[test]
    fn refusals_name_the_parameter_and_the_range() {
        let refuse = |pairs: &[(&str, RawValue)]| {
            Args::check(&SPEC, &given(pairs)).expect_err("must be refused")
        };
        let v = ("viscosity", RawValue::Number(1.0));
        let e = refuse(&[("viscosity", RawValue::Number(-3.0))]);
        assert_eq!(e.key.as_deref(), Some("viscosity"));
        assert_eq!(e.message, "expected a number ≥ 0 Pa·s, found -3");
        let e = refuse(&[v.clone(), ("tolerance", RawValue::Number(2.0))]);
        assert_eq!(e.message, "expected a number in (0, 1), found 2");
        let e = refuse(&[v.clone(), ("error", RawValue::Number(0.0))]);
        assert_eq!(e.message, "expected a percentage in (0, 100], found 0");
        let e = refuse(&[v.clone(), ("modulus", RawValue::Number(0.0))]);
        assert_eq!(e.message, "expected a Young's modulus > 0 Pa, found 0");
        let e = refuse(&[v.clone(), ("max_iterations", RawValue::Number(0.0))]);
        assert_eq!(e.message, "expected at least 1, found 0");
        let e = refuse(&[v.clone(), ("max_iterations", RawValue::Number(2.5))]);
        assert!(e.message.contains("whole number"), "{}", e.message);
        let e = refuse(&[v.clone(), ("warm_start", RawValue::Number(1.0))]);
        assert!(e.message.starts_with("invalid type"), "{}", e.message);
        let e = refuse(&[v.clone(), ("tolerance", RawValue::Number(f64::NAN))]);
        assert_eq!(e.key.as_deref(), Some("tolerance"));
        let e = refuse(&[v, ("viscositty", RawValue::Number(1.0))]);
        assert!(
            e.message
                .starts_with("unknown field `viscositty`, expected one of `method`, `viscosity`"),
            "{}",
            e.message
        );
        let e = refuse(&[]);
        assert_eq!(
            (e.key, e.message.as_str()),
            (None, "missing field `viscosity`")
        );
    }

    #[test]
    fn vectors_are_three_finite_numbers() {
        const VECTORS: MethodSpec = MethodSpec {
            name: "vectors",
            doc: "a method with vectors",
            params: &[
                Param::vector("field", "A/m", "H₀").default_vector([0.0, 0.0, 1.0]),
                Param::vector("at", "m", "where"),
            ],
        };
        let check = |pairs: &[(&str, RawValue)]| Args::check(&VECTORS, &given(pairs));
        let at = ("at", RawValue::Numbers(vec![1.0, -2.0, 3.5]));
        let a = check(std::slice::from_ref(&at)).unwrap();
        assert_eq!(a.vector("field"), [0.0, 0.0, 1.0]);
        assert_eq!(a.vector("at"), [1.0, -2.0, 3.5]);
        let e = check(&[]).unwrap_err();
        assert_eq!((e.key, e.message.as_str()), (None, "missing field `at`"));
        let refused = |raw: RawValue| check(&[at.clone(), ("field", raw)]).unwrap_err();
        let e = refused(RawValue::Numbers(vec![1.0, 2.0]));
        assert_eq!(e.key.as_deref(), Some("field"));
        assert_eq!(
            e.message,
            "expected three numbers [x, y, z] in A/m, found 2 numbers"
        );
        let e = refused(RawValue::Numbers(vec![1.0, f64::INFINITY, 0.0]));
        assert_eq!(e.message, "expected finite numbers, found inf at [1]");
        let e = refused(RawValue::Number(4.0));
        assert_eq!(
            e.message,
            "invalid type: number 4, expected three numbers [x, y, z]"
        );
    }

    #[test]
    fn iteration_bounds_belong_together() {
        let a = Args::check(
            &SPEC,
            &given(&[
                ("viscosity", RawValue::Number(1.0)),
                ("min_iterations", RawValue::Number(5.0)),
                ("max_iterations", RawValue::Number(3.0)),
            ]),
        )
        .unwrap();
        let e = a
            .iterations("min_iterations", "max_iterations")
            .unwrap_err();
        assert_eq!(e.key.as_deref(), Some("max_iterations"));
        assert!(e.message.contains("at least min_iterations (5)"));
    }

    #[test]
    fn ranges_describe_themselves() {
        assert_eq!(Range::open(-1.0, 0.5).describe(), "in (−1, 0.5)");
        assert_eq!(Range::POSITIVE.describe(), "> 0");
        assert!(!Range::POSITIVE.contains(f64::INFINITY));
        assert!(Range::UNIT.contains(1.0) && !Range::TOLERANCE.contains(1.0));
    }
}
