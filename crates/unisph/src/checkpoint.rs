//! Checkpoints: everything a world needs to go on as if it had never stopped.
//!
//! A world is rebuilt from its scene, then its state is read back over it: the particles, the
//! boundary samples that move, the solids' rest state, the clock, and what each stage keeps
//! between steps (warm starts, stresses, rigid bodies). Each stage names its own state in
//! [`crate::stage::Stage::state`], one method that both saves and loads through a [`State`], so
//! the two cannot drift apart.
//!
//! The file: a magic line, the format version, the size of `Real`, a caller's metadata (the CLI
//! and Python keep the scene as run there), then one record per value (name, kind, length,
//! bytes), then a 64-bit FNV-1a hash of everything before it. A file that is not a checkpoint,
//! of another version or precision, damaged, or of another scene is refused with what differs;
//! no count read from a file allocates more than the file holds.

use crate::neighbors::NeighborList;
use crate::{Mat3, Quat, Real, Vec3};

/// The first bytes of every checkpoint.
pub const MAGIC: &[u8] = b"unisph checkpoint\n";
/// The layout of the records; a change that makes old files unreadable raises it.
pub const VERSION: u32 = 1;

/// Why a checkpoint cannot be read.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    #[error("not a unisph checkpoint (it does not start with the checkpoint header)")]
    Foreign,
    #[error("checkpoint format version {found}, this build reads version {expected}")]
    Version { found: u32, expected: u32 },
    #[error("checkpoint of a {found}-bit build, this build computes in {expected}-bit floats")]
    Precision { found: u32, expected: u32 },
    #[error("damaged checkpoint: {0}")]
    Damaged(String),
    #[error("checkpoint of another scene or build: {0}")]
    Mismatch(String),
}

/// FNV-1a, 64 bit, over `bytes`: enough to tell a damaged file from the one written.
pub fn fnv1a(bytes: &[u8]) -> u64 {
    let mut hash = 0xcbf2_9ce4_8422_2325u64;
    for &b in bytes {
        hash ^= u64::from(b);
        hash = hash.wrapping_mul(0x0100_0000_01b3);
    }
    hash
}

/// Bytes being read, front to back.
pub struct Bytes<'a> {
    data: &'a [u8],
}

impl<'a> Bytes<'a> {
    pub fn new(data: &'a [u8]) -> Self {
        Self { data }
    }

    pub fn remaining(&self) -> usize {
        self.data.len()
    }

    pub fn take(&mut self, n: usize) -> Result<&'a [u8], CheckpointError> {
        if n > self.data.len() {
            return Err(CheckpointError::Damaged(format!(
                "it ends {} bytes early",
                n - self.data.len()
            )));
        }
        let (head, tail) = self.data.split_at(n);
        self.data = tail;
        Ok(head)
    }

    fn array<const N: usize>(&mut self) -> Result<[u8; N], CheckpointError> {
        let mut a = [0u8; N];
        a.copy_from_slice(self.take(N)?);
        Ok(a)
    }

    /// A count of items of at least `item` bytes each, refused if the rest cannot hold them.
    fn count(&mut self, item: usize) -> Result<usize, CheckpointError> {
        let n = u64::from_le_bytes(self.array()?);
        match usize::try_from(n) {
            Ok(n) if n.saturating_mul(item.max(1)) <= self.data.len() => Ok(n),
            _ => Err(CheckpointError::Damaged(format!(
                "a count of {n} items with {} bytes left",
                self.data.len()
            ))),
        }
    }

    fn text(&mut self) -> Result<&'a str, CheckpointError> {
        let n = self.count(1)?;
        std::str::from_utf8(self.take(n)?)
            .map_err(|_| CheckpointError::Damaged("a name that is not UTF-8".into()))
    }
}

fn put_text(out: &mut Vec<u8>, s: &str) {
    out.extend_from_slice(&(s.len() as u64).to_le_bytes());
    out.extend_from_slice(s.as_bytes());
}

/// A value a checkpoint can hold.
pub trait Value: Sized {
    /// Its kind as the file names it ("f32", "[vec3<f32>]"): a record of another kind is refused.
    fn kind() -> String;
    /// The fewest bytes one value takes in the file.
    const MIN_BYTES: usize;
    fn put(&self, out: &mut Vec<u8>);
    fn get(r: &mut Bytes) -> Result<Self, CheckpointError>;
}

macro_rules! number_value {
    ($($t:ty),*) => {$(
        impl Value for $t {
            fn kind() -> String {
                stringify!($t).into()
            }
            const MIN_BYTES: usize = std::mem::size_of::<$t>();
            fn put(&self, out: &mut Vec<u8>) {
                out.extend_from_slice(&self.to_le_bytes());
            }
            fn get(r: &mut Bytes) -> Result<Self, CheckpointError> {
                Ok(<$t>::from_le_bytes(r.array()?))
            }
        }
    )*};
}
number_value!(f32, f64, u16, u32, u64);

impl Value for bool {
    fn kind() -> String {
        "bool".into()
    }
    const MIN_BYTES: usize = 1;
    fn put(&self, out: &mut Vec<u8>) {
        out.push(u8::from(*self));
    }
    fn get(r: &mut Bytes) -> Result<Self, CheckpointError> {
        match r.array::<1>()?[0] {
            0 => Ok(false),
            1 => Ok(true),
            b => Err(CheckpointError::Damaged(format!("a flag of value {b}"))),
        }
    }
}

impl Value for usize {
    fn kind() -> String {
        "u64".into()
    }
    const MIN_BYTES: usize = 8;
    fn put(&self, out: &mut Vec<u8>) {
        (*self as u64).put(out);
    }
    fn get(r: &mut Bytes) -> Result<Self, CheckpointError> {
        let n = u64::get(r)?;
        usize::try_from(n).map_err(|_| CheckpointError::Damaged(format!("a size of {n}")))
    }
}

impl Value for String {
    fn kind() -> String {
        "text".into()
    }
    const MIN_BYTES: usize = 8;
    fn put(&self, out: &mut Vec<u8>) {
        put_text(out, self);
    }
    fn get(r: &mut Bytes) -> Result<Self, CheckpointError> {
        r.text().map(str::to_owned)
    }
}

/// Real numbers in a row: vectors, quaternions and matrices as their components.
macro_rules! reals_value {
    ($t:ty, $name:literal, $n:literal, |$v:ident| $to:expr, |$a:ident| $from:expr) => {
        impl Value for $t {
            fn kind() -> String {
                format!("{}<{}>", $name, Real::kind())
            }
            const MIN_BYTES: usize = $n * std::mem::size_of::<Real>();
            fn put(&self, out: &mut Vec<u8>) {
                let $v = self;
                let a: [Real; $n] = $to;
                for x in a {
                    x.put(out);
                }
            }
            fn get(r: &mut Bytes) -> Result<Self, CheckpointError> {
                let mut $a = [0.0 as Real; $n];
                for x in &mut $a {
                    *x = Real::get(r)?;
                }
                Ok($from)
            }
        }
    };
}
reals_value!(Vec3, "vec3", 3, |v| v.to_array(), |a| Vec3::from_array(a));

// With the f64 feature `Vec3` is this type.
#[cfg(not(feature = "f64"))]
impl Value for glam::DVec3 {
    fn kind() -> String {
        "vec3<f64>".into()
    }
    const MIN_BYTES: usize = 24;
    fn put(&self, out: &mut Vec<u8>) {
        for x in self.to_array() {
            x.put(out);
        }
    }
    fn get(r: &mut Bytes) -> Result<Self, CheckpointError> {
        Ok(glam::DVec3::new(f64::get(r)?, f64::get(r)?, f64::get(r)?))
    }
}
reals_value!(Quat, "quat", 4, |v| v.to_array(), |a| Quat::from_array(a));
reals_value!(Mat3, "mat3", 9, |v| v.to_cols_array(), |a| {
    Mat3::from_cols_array(&a)
});

impl<T: Value> Value for Vec<T> {
    fn kind() -> String {
        format!("[{}]", T::kind())
    }
    const MIN_BYTES: usize = 8;
    fn put(&self, out: &mut Vec<u8>) {
        self.len().put(out);
        for x in self {
            x.put(out);
        }
    }
    fn get(r: &mut Bytes) -> Result<Self, CheckpointError> {
        let n = r.count(T::MIN_BYTES)?;
        let mut v = Vec::with_capacity(n);
        for _ in 0..n {
            v.push(T::get(r)?);
        }
        Ok(v)
    }
}

impl<T: Value> Value for Option<T> {
    fn kind() -> String {
        format!("{}?", T::kind())
    }
    const MIN_BYTES: usize = 1;
    fn put(&self, out: &mut Vec<u8>) {
        self.is_some().put(out);
        if let Some(x) = self {
            x.put(out);
        }
    }
    fn get(r: &mut Bytes) -> Result<Self, CheckpointError> {
        Ok(if bool::get(r)? {
            Some(T::get(r)?)
        } else {
            None
        })
    }
}

impl<A: Value, B: Value> Value for (A, B) {
    fn kind() -> String {
        format!("({}, {})", A::kind(), B::kind())
    }
    const MIN_BYTES: usize = A::MIN_BYTES + B::MIN_BYTES;
    fn put(&self, out: &mut Vec<u8>) {
        self.0.put(out);
        self.1.put(out);
    }
    fn get(r: &mut Bytes) -> Result<Self, CheckpointError> {
        Ok((A::get(r)?, B::get(r)?))
    }
}

impl Value for NeighborList {
    fn kind() -> String {
        "neighbour list".into()
    }
    const MIN_BYTES: usize = 16;
    fn put(&self, out: &mut Vec<u8>) {
        self.offsets.put(out);
        self.indices.put(out);
    }
    fn get(r: &mut Bytes) -> Result<Self, CheckpointError> {
        let (offsets, indices) = (Vec::<u32>::get(r)?, Vec::<u32>::get(r)?);
        let ordered = offsets.windows(2).all(|w| w[0] <= w[1]);
        let last = offsets.last().map_or(0, |&o| o as usize);
        if !ordered || last != indices.len() || offsets.first().is_some_and(|&o| o != 0) {
            return Err(CheckpointError::Damaged(
                "a neighbour list whose offsets do not fit its indices".into(),
            ));
        }
        Ok(Self { offsets, indices })
    }
}

/// A struct whose fields are values, with `Default` for the rest:
/// `record_value!(Type, "kind", field: FieldType, ...)`.
#[macro_export]
macro_rules! record_value {
    ($t:ty, $kind:literal, $($field:ident: $ft:ty),+ $(,)?) => {
        impl $crate::checkpoint::Value for $t {
            fn kind() -> String {
                $kind.into()
            }
            const MIN_BYTES: usize = 0 $(+ <$ft as $crate::checkpoint::Value>::MIN_BYTES)+;
            fn put(&self, out: &mut Vec<u8>) {
                $(<$ft as $crate::checkpoint::Value>::put(&self.$field, out);)+
            }
            fn get(
                r: &mut $crate::checkpoint::Bytes,
            ) -> Result<Self, $crate::checkpoint::CheckpointError> {
                let mut v = <$t>::default();
                $(v.$field = <$ft as $crate::checkpoint::Value>::get(r)?;)+
                Ok(v)
            }
        }
    };
}

/// Saving or loading.
enum Mode<'a> {
    Save(&'a mut Vec<u8>),
    Load(Bytes<'a>),
}

/// The state of a world, passed through every part of it in the same order to save and to load.
pub struct State<'a> {
    mode: Mode<'a>,
    scope: String,
}

impl<'a> State<'a> {
    /// Append records to `out`.
    pub fn saving(out: &'a mut Vec<u8>) -> Self {
        Self {
            mode: Mode::Save(out),
            scope: String::new(),
        }
    }

    /// Read records from `bytes`.
    pub fn loading(bytes: &'a [u8]) -> Self {
        Self {
            mode: Mode::Load(Bytes::new(bytes)),
            scope: String::new(),
        }
    }

    pub fn is_loading(&self) -> bool {
        matches!(self.mode, Mode::Load(_))
    }

    /// Bytes not read yet (loading), so a caller can tell a longer file from its own.
    pub fn remaining(&self) -> usize {
        match &self.mode {
            Mode::Save(_) => 0,
            Mode::Load(r) => r.remaining(),
        }
    }

    /// Name the records that follow `scope/…` (a stage's name), until the next call.
    pub fn scope(&mut self, scope: &str) {
        self.scope = scope.to_owned();
    }

    /// Save `v` under `name`, or replace it with the value the file holds there.
    pub fn value<T: Value>(&mut self, name: &str, v: &mut T) -> Result<(), CheckpointError> {
        let full = if self.scope.is_empty() {
            name.to_owned()
        } else {
            format!("{}/{name}", self.scope)
        };
        match &mut self.mode {
            Mode::Save(out) => {
                put_text(out, &full);
                put_text(out, &T::kind());
                let at = out.len();
                out.extend_from_slice(&0u64.to_le_bytes());
                v.put(out);
                let len = (out.len() - at - 8) as u64;
                out[at..at + 8].copy_from_slice(&len.to_le_bytes());
                Ok(())
            }
            Mode::Load(r) => {
                let found = r.text()?;
                if found != full {
                    return Err(CheckpointError::Mismatch(format!(
                        "expected the record `{full}`, found `{found}`"
                    )));
                }
                let kind = r.text()?;
                if kind != T::kind() {
                    return Err(CheckpointError::Mismatch(format!(
                        "`{full}` holds {kind}, expected {}",
                        T::kind()
                    )));
                }
                let len = r.count(1)?;
                let mut body = Bytes::new(r.take(len)?);
                *v = T::get(&mut body)?;
                if body.remaining() != 0 {
                    return Err(CheckpointError::Damaged(format!(
                        "`{full}` has {} bytes more than its value",
                        body.remaining()
                    )));
                }
                Ok(())
            }
        }
    }

    /// [`State::value`], refusing on load a vector whose length is not `len` (a per-particle or
    /// per-sample array of the world as built).
    pub fn sized<T: Value>(
        &mut self,
        name: &str,
        v: &mut Vec<T>,
        len: usize,
    ) -> Result<(), CheckpointError> {
        self.value(name, v)?;
        if v.len() != len {
            return Err(CheckpointError::Mismatch(format!(
                "`{name}` holds {} values, this world has {len}",
                v.len()
            )));
        }
        Ok(())
    }

    /// One field of each of `items` (which the world as built already has), as one record.
    pub fn each<I, T: Value + Clone>(
        &mut self,
        name: &str,
        items: &mut [I],
        field: impl Fn(&mut I) -> &mut T,
    ) -> Result<(), CheckpointError> {
        let mut values: Vec<T> = items.iter_mut().map(|i| field(i).clone()).collect();
        self.sized(name, &mut values, items.len())?;
        for (i, v) in items.iter_mut().zip(values) {
            *field(i) = v;
        }
        Ok(())
    }
}

impl crate::World {
    /// A checkpoint of the world between two steps, with the caller's `meta` (the scene as run,
    /// for a rebuild) in its header.
    pub fn checkpoint(&mut self, meta: &str) -> Vec<u8> {
        let mut body = Vec::new();
        // Saving cannot fail: every check is on load.
        let _ = self.state(&mut State::saving(&mut body));
        assemble(meta, &body)
    }

    /// Go on from checkpoint `bytes`, over a world built from the scene it was taken of. On an
    /// error the world is left part loaded: drop it.
    pub fn resume_from(&mut self, bytes: &[u8]) -> Result<(), CheckpointError> {
        let (_, body) = open(bytes)?;
        let mut s = State::loading(body);
        self.state(&mut s)?;
        if s.remaining() != 0 {
            return Err(CheckpointError::Mismatch(format!(
                "{} bytes of records this world has no place for",
                s.remaining()
            )));
        }
        Ok(())
    }

    /// The world's state in one order for saving and loading: clock, particles, boundary
    /// samples, solids' rest state, then each stage's own.
    fn state(&mut self, s: &mut State) -> Result<(), CheckpointError> {
        s.scope("world");
        s.value("time", &mut self.time)?;
        s.value("steps", &mut self.steps)?;
        s.value("last_dt", &mut self.last_dt)?;
        s.value("last_limit", &mut self.last_limit)?;
        s.value("last_v_max", &mut self.last_v_max)?;
        let mut reason = self.last_limit_reason.to_string();
        s.value("last_limit_reason", &mut reason)?;
        if s.is_loading() {
            self.last_limit_reason = reason.into();
        }
        s.scope("particles");
        let p = &mut self.particles;
        let n = p.len();
        s.sized("x", &mut p.x, n)?;
        s.sized("v", &mut p.v, n)?;
        s.sized("a", &mut p.a, n)?;
        s.sized("density", &mut p.density, n)?;
        s.sized("pressure", &mut p.pressure, n)?;
        s.sized("mass", &mut p.mass, n)?;
        s.sized("rest_density", &mut p.rest_density, n)?;
        s.sized("rest_volume", &mut p.rest_volume, n)?;
        s.sized("material", &mut p.material, n)?;
        s.sized("id", &mut p.id, n)?;
        let materials = self.materials.len();
        let mut seen = vec![false; n];
        for (&m, &id) in p.material.iter().zip(&p.id) {
            let fresh = seen
                .get_mut(id as usize)
                .map(|s| !std::mem::replace(s, true));
            if m as usize >= materials || fresh != Some(true) {
                return Err(CheckpointError::Mismatch(
                    "particle materials or ids that this world does not have".into(),
                ));
            }
        }
        s.scope("");
        self.boundary.state(s)?;
        self.solids.state(s)?;
        for stage in self.pipeline.stages_mut() {
            s.scope(stage.name());
            stage.state(s)?;
        }
        Ok(())
    }
}

/// A checkpoint's bytes: header, `meta`, the records `body` wrote, the hash.
pub fn assemble(meta: &str, body: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(body.len() + meta.len() + 64);
    out.extend_from_slice(MAGIC);
    VERSION.put(&mut out);
    (8 * std::mem::size_of::<Real>() as u32).put(&mut out);
    put_text(&mut out, meta);
    out.extend_from_slice(body);
    let hash = fnv1a(&out);
    hash.put(&mut out);
    out
}

/// The metadata and the records of a checkpoint, once its header and hash are checked.
pub fn open(bytes: &[u8]) -> Result<(&str, &[u8]), CheckpointError> {
    if !bytes.starts_with(MAGIC) {
        return Err(CheckpointError::Foreign);
    }
    let mut r = Bytes::new(&bytes[MAGIC.len()..]);
    let version = u32::get(&mut r).map_err(|_| CheckpointError::Foreign)?;
    if version != VERSION {
        return Err(CheckpointError::Version {
            found: version,
            expected: VERSION,
        });
    }
    let Some(content) = bytes.len().checked_sub(8) else {
        return Err(CheckpointError::Damaged("it is cut short".into()));
    };
    let mut tail = [0u8; 8];
    tail.copy_from_slice(&bytes[content..]);
    if content < MAGIC.len() + 8 || fnv1a(&bytes[..content]) != u64::from_le_bytes(tail) {
        return Err(CheckpointError::Damaged(
            "its hash does not match its content (cut short or changed after it was written)"
                .into(),
        ));
    }
    let mut r = Bytes::new(&bytes[MAGIC.len() + 4..content]);
    let bits = u32::get(&mut r)?;
    let expected = 8 * std::mem::size_of::<Real>() as u32;
    if bits != expected {
        return Err(CheckpointError::Precision {
            found: bits,
            expected,
        });
    }
    let meta = r.text()?;
    Ok((meta, r.data))
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn roundtrip(a: &mut Vec<Vec3>, b: &mut u64) -> Vec<u8> {
        let mut body = Vec::new();
        let mut s = State::saving(&mut body);
        s.scope("stage");
        s.value("x", a).unwrap();
        s.value("n", b).unwrap();
        assemble("{\"scene\": 1}", &body)
    }

    #[test]
    fn values_come_back_bit_for_bit_and_damage_is_refused() {
        let mut x = vec![
            Vec3::new(0.1, -2.5e-7, 3.0),
            Vec3::splat(Real::MIN_POSITIVE),
        ];
        let mut n = 42u64;
        let file = roundtrip(&mut x, &mut n);
        let (meta, body) = open(&file).unwrap();
        assert_eq!(meta, "{\"scene\": 1}");
        let (mut y, mut m) = (Vec::new(), 0u64);
        let mut s = State::loading(body);
        s.scope("stage");
        s.value("x", &mut y).unwrap();
        s.value("n", &mut m).unwrap();
        assert_eq!(s.remaining(), 0);
        let bits =
            |v: &[Vec3]| -> Vec<_> { v.iter().map(|v| v.to_array().map(Real::to_bits)).collect() };
        assert_eq!(bits(&x), bits(&y));
        assert_eq!(m, 42);

        // Every single flipped byte is refused, none panics.
        for i in 0..file.len() {
            let mut bad = file.clone();
            bad[i] ^= 0x10;
            assert!(open(&bad).is_err(), "flipped byte {i} accepted");
        }
        // Cut short anywhere.
        for n in 0..file.len() {
            assert!(open(&file[..n]).is_err());
        }
        assert!(matches!(
            open(b"{\"particles\": []}"),
            Err(CheckpointError::Foreign)
        ));
    }

    #[test]
    fn a_record_of_another_name_kind_or_size_is_refused() {
        let mut x = vec![Vec3::ONE; 3];
        let mut n = 1u64;
        let file = roundtrip(&mut x, &mut n);
        let (_, body) = open(&file).unwrap();
        let mut s = State::loading(body);
        s.scope("other");
        let e = s.value("x", &mut Vec::<Vec3>::new()).unwrap_err();
        assert!(
            e.to_string().contains("expected the record `other/x`"),
            "{e}"
        );
        let mut s = State::loading(body);
        s.scope("stage");
        let e = s.value("x", &mut Vec::<Real>::new()).unwrap_err();
        assert!(e.to_string().contains("holds [vec3"), "{e}");
        let mut s = State::loading(body);
        s.scope("stage");
        let e = s.sized("x", &mut Vec::<Vec3>::new(), 4).unwrap_err();
        assert!(
            e.to_string().contains("holds 3 values, this world has 4"),
            "{e}"
        );
    }

    #[test]
    fn a_count_larger_than_the_file_allocates_nothing() {
        let mut r = Bytes::new(&[0xff; 16]);
        assert!(Vec::<Vec3>::get(&mut r).is_err());
    }
}
