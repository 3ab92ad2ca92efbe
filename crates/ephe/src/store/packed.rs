//! Symmetric matrices in checkpoints, packed: the lower triangle's n(n+1)/2 values, row by
//! row, as little-endian IEEE 754 doubles: in standard base64 in a JSON file
//! (`{"lower_f64le_base64": "..."}`), as a byte string in a CBOR one (`{"lower_f64le":
//! bytes}`, see [`crate::state::Encoding`]). Lossless, a quarter of the size of a JSON array
//! of the whole matrix, and read in a fraction of the time; any language decodes it
//! (`numpy.frombuffer(base64.b64decode(s), "<f8")`, or `numpy.frombuffer(b, "<f8")` of the
//! bytes). A plain JSON array of all n x n values (the format before packing) is read too.
//! [`dense`] packs any vector whole the same way (`{"f64le_base64": "..."}` or `{"f64le":
//! bytes}`), for matrices that are not symmetric (CMA-ES's eigenvectors).
//!
//! The matrix in memory is n x n; being symmetric, it is the same row-major and
//! column-major.

use base64::Engine;
use base64::engine::general_purpose::STANDARD;
use base64_simd::Out;
use serde::de::{Error as _, MapAccess, Visitor};
use serde::ser::SerializeMap;
use serde::{Deserialize, Deserializer, Serialize, Serializer};
use std::borrow::Cow;
use std::cell::Cell;

/// The keys of a packed symmetric matrix: its base64 text (JSON), its raw bytes (CBOR).
const SYMMETRIC_KEYS: &[&str] = &["lower_f64le_base64", "lower_f64le"];

/// The keys of a vector packed whole ([`dense`]), likewise.
const DENSE_KEYS: &[&str] = &["f64le_base64", "f64le"];

thread_local! {
    /// Set while a state is written as CBOR (see [`raw_bytes`]).
    static RAW: Cell<bool> = const { Cell::new(false) };
    /// Set while a state is written by serde_json (see [`json_strings_raw`]).
    static JSON: Cell<bool> = const { Cell::new(false) };
}

/// Runs `f` with `flag` set to `value`, and restores it after (a panic included).
fn with_flag_as<R>(
    flag: &'static std::thread::LocalKey<Cell<bool>>,
    value: bool,
    f: impl FnOnce() -> R,
) -> R {
    struct Restore(&'static std::thread::LocalKey<Cell<bool>>, bool);
    impl Drop for Restore {
        fn drop(&mut self) {
            self.0.with(|v| v.set(self.1));
        }
    }
    let _restore = Restore(flag, flag.with(|v| v.replace(value)));
    f()
}

/// Runs `f` with `flag` set, and restores it after.
fn with_flag<R>(flag: &'static std::thread::LocalKey<Cell<bool>>, f: impl FnOnce() -> R) -> R {
    with_flag_as(flag, true, f)
}

/// A writer that runs its inner writer's calls with both flags cleared: the caller's
/// writer, handed to a serializer inside [`raw_bytes`] or [`json_strings_raw`], may
/// serialise packed vectors of its own (a tee to another format, a log), which must come
/// out as they would anywhere else.
pub(crate) struct Unflagged<W>(pub(crate) W);

impl<W> Unflagged<W> {
    /// Runs `f` on the inner writer with both flags cleared.
    fn plain<R>(&mut self, f: impl FnOnce(&mut W) -> R) -> R {
        with_flag_as(&RAW, false, || {
            with_flag_as(&JSON, false, || f(&mut self.0))
        })
    }
}

impl<W: std::io::Write> std::io::Write for Unflagged<W> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.plain(|w| w.write(buf))
    }
    fn write_all(&mut self, buf: &[u8]) -> std::io::Result<()> {
        self.plain(|w| w.write_all(buf))
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.plain(std::io::Write::flush)
    }
}

/// Runs `f`, a serialisation by `serde_json` (and by nothing else: the packed vectors are
/// then serde_json's `RawValue`s), with the packed vectors' base64 handed over as ready
/// JSON strings, which serde_json writes as they are: base64 needs no escapes, and its
/// scan for them cost more than the encoding (1.6 ns a byte, about 1.7 ms of a CMA-ES
/// `ephe tell` at 256 parameters). serde_json still checks each string once, faster.
pub(crate) fn json_strings_raw<R>(f: impl FnOnce() -> R) -> R {
    with_flag(&JSON, f)
}

/// True inside [`json_strings_raw`].
fn writing_json() -> bool {
    JSON.with(Cell::get)
}

/// Runs `f` (a serialisation) with the packed vectors written as raw byte strings
/// (`{"lower_f64le": bytes}`, `{"f64le": bytes}`) instead of base64 text: what a binary
/// format such as CBOR holds natively, with nothing to encode or decode.
///
/// A flag rather than `Serializer::is_human_readable`, because serde's wrappers for
/// internally tagged enums and flattened fields (the optimizer in a state, its shared
/// core) do not pass that on: below them every serializer says it is human-readable.
pub(crate) fn raw_bytes<R>(f: impl FnOnce() -> R) -> R {
    with_flag(&RAW, f)
}

/// True inside [`raw_bytes`].
fn writing_raw() -> bool {
    RAW.with(Cell::get)
}

/// A packed vector as it is read: base64 text or raw bytes, each borrowed from the text or
/// bytes being read where it can be (no copy of a large string).
enum Encoded<'a> {
    Base64(Cow<'a, str>),
    Raw(Cow<'a, [u8]>),
}

/// A string, borrowed from the text being read where it can be (serde's own `Cow<str>`
/// always copies).
struct Text<'a>(Cow<'a, str>);

impl<'de> Deserialize<'de> for Text<'de> {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct TextVisitor;
        impl<'de> Visitor<'de> for TextVisitor {
            type Value = Text<'de>;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a string")
            }
            fn visit_borrowed_str<E>(self, v: &'de str) -> Result<Text<'de>, E> {
                Ok(Text(Cow::Borrowed(v)))
            }
            fn visit_str<E>(self, v: &str) -> Result<Text<'de>, E> {
                Ok(Text(Cow::Owned(v.to_owned())))
            }
            fn visit_string<E>(self, v: String) -> Result<Text<'de>, E> {
                Ok(Text(Cow::Owned(v)))
            }
        }
        d.deserialize_str(TextVisitor)
    }
}

/// A byte string, borrowed from the bytes being read where it can be.
struct Bytes<'a>(Cow<'a, [u8]>);

impl<'de> Deserialize<'de> for Bytes<'de> {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct BytesVisitor;
        impl<'de> Visitor<'de> for BytesVisitor {
            type Value = Bytes<'de>;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a byte string of little-endian doubles")
            }
            fn visit_borrowed_bytes<E>(self, v: &'de [u8]) -> Result<Bytes<'de>, E> {
                Ok(Bytes(Cow::Borrowed(v)))
            }
            fn visit_bytes<E>(self, v: &[u8]) -> Result<Bytes<'de>, E> {
                Ok(Bytes(Cow::Owned(v.to_vec())))
            }
            fn visit_byte_buf<E>(self, v: Vec<u8>) -> Result<Bytes<'de>, E> {
                Ok(Bytes(Cow::Owned(v)))
            }
        }
        d.deserialize_bytes(BytesVisitor)
    }
}

/// Reads the one-key map of a packed vector: `{keys[0]: "base64"}` or `{keys[1]: bytes}`.
fn read_encoded<'de, A: MapAccess<'de>>(
    mut map: A,
    keys: &'static [&'static str],
) -> Result<Encoded<'de>, A::Error> {
    let mut found: Option<Encoded<'de>> = None;
    while let Some(Text(key)) = map.next_key::<Text<'de>>()? {
        let value = if key == keys[0] {
            Encoded::Base64(map.next_value::<Text<'de>>()?.0)
        } else if key == keys[1] {
            Encoded::Raw(map.next_value::<Bytes>()?.0)
        } else {
            return Err(A::Error::unknown_field(&key, keys));
        };
        if found.replace(value).is_some() {
            return Err(A::Error::custom(format!(
                "a packed vector holds one of `{}` and `{}`, once",
                keys[0], keys[1]
            )));
        }
    }
    found.ok_or_else(|| A::Error::missing_field(keys[0]))
}

/// The packed form or a full JSON array, told apart by their first token (serde's
/// untagged enums would buffer a copy of the whole value first).
enum Stored<'a> {
    Packed(Encoded<'a>),
    Full(Vec<f64>),
}

impl<'de> Deserialize<'de> for Stored<'de> {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        d.deserialize_any(StoredVisitor)
    }
}

struct StoredVisitor;

impl<'de> serde::de::Visitor<'de> for StoredVisitor {
    type Value = Stored<'de>;

    fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.write_str(
            r#"{"lower_f64le_base64": "..."}, {"lower_f64le": bytes} or an array of numbers"#,
        )
    }
    fn visit_map<A: MapAccess<'de>>(self, map: A) -> Result<Stored<'de>, A::Error> {
        read_encoded(map, SYMMETRIC_KEYS).map(Stored::Packed)
    }
    fn visit_seq<A: serde::de::SeqAccess<'de>>(self, seq: A) -> Result<Stored<'de>, A::Error> {
        Vec::<f64>::deserialize(serde::de::value::SeqAccessDeserializer::new(seq)).map(Stored::Full)
    }
}

/// A one-key map `{key: value}`, as a packed vector is written.
struct OneKey<'k, V> {
    key: &'k str,
    value: V,
}

impl<V: Serialize> Serialize for OneKey<'_, V> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut map = s.serialize_map(Some(1))?;
        map.serialize_entry(self.key, &self.value)?;
        map.end()
    }
}

/// The values of `runs` (slices, in order) as one byte string of little-endian doubles.
struct RawDoubles<I> {
    runs: I,
    count: usize,
}

impl<'a, I: Iterator<Item = &'a [f64]> + Clone> Serialize for RawDoubles<I> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut runs = self.runs.clone();
        let first = runs.next().unwrap_or_default();
        #[cfg(target_endian = "little")]
        if first.len() == self.count {
            // One run (a dense vector): its memory is already the bytes to write.
            return s.serialize_bytes(bytemuck::cast_slice(first));
        }
        let mut bytes = Vec::with_capacity(self.count * 8);
        for v in std::iter::once(first).chain(runs).flatten() {
            bytes.extend_from_slice(&v.to_le_bytes());
        }
        s.serialize_bytes(&bytes)
    }
}

/// Writes the values of `runs` (slices, in order, `count` values in all) packed under
/// `keys`: base64 text, or raw bytes inside [`raw_bytes`].
fn serialize_runs<'a, S: Serializer>(
    runs: impl Iterator<Item = &'a [f64]> + Clone,
    count: usize,
    keys: &'static [&'static str],
    s: S,
) -> Result<S::Ok, S::Error> {
    if writing_raw() {
        OneKey {
            key: keys[1],
            value: RawDoubles { runs, count },
        }
        .serialize(s)
    } else if writing_json() {
        // The JSON string whole, `"` and base64 and `"`, of exactly the capacity needed
        // (so that RawValue keeps it as it is).
        let mut text = String::with_capacity(2 + base64_simd::STANDARD.encoded_length(count * 8));
        text.push('"');
        for_each_piece(runs, |piece| {
            base64_simd::STANDARD.encode_append(piece, &mut text);
            Ok::<(), std::convert::Infallible>(())
        })
        .unwrap_or_else(|never| match never {});
        text.push('"');
        // SAFETY: `from_string_unchecked`'s one condition is that the text is a single
        // well-formed JSON value without surrounding whitespace: it is a string of
        // base64's characters (letters, digits, `+`, `/`, `=`, none of which JSON
        // escapes) between two quotes. (Its check would cost a scan of the whole text, the
        // cost this path exists to avoid: 0.4 ms of a CMA-ES `ephe tell` at 256
        // parameters.) The state tests compare this text with serde_json's own.
        #[allow(unsafe_code)]
        let raw = unsafe { serde_json::value::RawValue::from_string_unchecked(text) };
        OneKey {
            key: keys[0],
            value: raw,
        }
        .serialize(s)
    } else {
        OneKey {
            key: keys[0],
            value: Base64Doubles { runs },
        }
        .serialize(s)
    }
}

/// Bytes encoded at a time: a multiple of 3 (so that the base64 of the blocks, one after
/// the other, is the base64 of the whole: no padding between) and of 8 (whole doubles).
/// Streamed to a serializer block by block, no string of a whole matrix is made; inside
/// [`json_strings_raw`] the blocks (or a dense vector's memory, whole) are encoded into one
/// string of the whole vector, which serde_json then writes as it is.
const BLOCK_BYTES: usize = 3 * 8 * 1024;

/// The base64 characters of one block.
#[cfg(test)]
const BLOCK_CHARS: usize = BLOCK_BYTES / 3 * 4;

/// The values of `runs` (slices, in order) as little-endian doubles in standard base64,
/// formatted block by block wherever they are written (a serializer's `collect_str`, or a
/// string for [`json_strings_raw`]). The base64 is `base64_simd`'s (AVX2 where the
/// processor has it: about five times the `base64` crate's speed here, the same text; the
/// tests compare the two).
struct Base64Doubles<I> {
    runs: I,
}

impl<'a, I: Iterator<Item = &'a [f64]> + Clone> std::fmt::Display for Base64Doubles<I> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        // The base64 of a whole block at most, as large as the vector needs.
        let bytes = self
            .runs
            .clone()
            .map(<[f64]>::len)
            .sum::<usize>()
            .saturating_mul(8);
        let mut chars = vec![0u8; base64_simd::STANDARD.encoded_length(bytes.min(BLOCK_BYTES))];
        for_each_piece(self.runs.clone(), |piece| {
            for block in piece.chunks(BLOCK_BYTES) {
                // `chars` holds the base64 of a whole block (`encode_as_str` would panic
                // on a shorter buffer).
                f.write_str(
                    base64_simd::STANDARD.encode_as_str(block, Out::from_slice(&mut chars)),
                )?;
            }
            Ok(())
        })
    }
}

/// Hands `emit` the little-endian bytes of the values of `runs` (slices, in order) in
/// pieces whose lengths are multiples of 3 but for the last non-empty one's (an empty
/// piece may follow it), so that the base64 of the pieces, one after the other, is the
/// base64 of the whole (no padding between): a single run (a dense vector) on a
/// little-endian machine as it lies in memory, anything else copied into blocks of
/// [`BLOCK_BYTES`] (the rows of a lower triangle).
fn for_each_piece<'a, E>(
    runs: impl Iterator<Item = &'a [f64]> + Clone,
    mut emit: impl FnMut(&[u8]) -> Result<(), E>,
) -> Result<(), E> {
    if cfg!(target_endian = "little") && runs.clone().nth(1).is_none() {
        let run = runs.clone().next().unwrap_or_default();
        return emit(bytemuck::cast_slice(run));
    }
    let bytes = runs
        .clone()
        .map(<[f64]>::len)
        .sum::<usize>()
        .saturating_mul(8);
    let mut block = vec![0u8; bytes.min(BLOCK_BYTES)];
    let mut filled = 0;
    for mut run in runs {
        while !run.is_empty() {
            let room = (block.len() - filled) / 8;
            let (now, rest) = run.split_at(room.min(run.len()));
            for (to, v) in block[filled..].chunks_exact_mut(8).zip(now) {
                to.copy_from_slice(&v.to_le_bytes());
            }
            filled += now.len() * 8;
            run = rest;
            if filled == block.len() {
                emit(&block)?;
                filled = 0;
            }
        }
    }
    emit(&block[..filled])
}

impl<'a, I: Iterator<Item = &'a [f64]> + Clone> Serialize for Base64Doubles<I> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

/// The values of `runs` (slices, in order) as little-endian doubles in standard base64, as
/// one string (for the tests; the state files stream [`Base64Doubles`]).
#[cfg(test)]
fn encode<'a>(runs: impl Iterator<Item = &'a [f64]> + Clone) -> String {
    Base64Doubles { runs }.to_string()
}

/// The number of doubles `text` (standard base64, padded) decodes to, or why it cannot be
/// a whole number of them; `what` names the values in the message.
fn decoded_count(text: &str, what: &str) -> Result<usize, String> {
    let padding = text
        .bytes()
        .rev()
        .take(2)
        .take_while(|&b| b == b'=')
        .count();
    let bytes = (text.len() / 4 * 3).saturating_sub(padding);
    if text.len().is_multiple_of(4) && bytes.is_multiple_of(8) {
        return Ok(bytes / 8);
    }
    // Not a whole number of doubles: decoding it whole says whether it is base64 at all
    // first, in the decoder's own words, as reading it whole always did.
    match STANDARD.decode(text) {
        Err(e) => Err(format!("{what} are not base64: {e}")),
        Ok(bytes) if bytes.len().is_multiple_of(8) => Ok(bytes.len() / 8),
        Ok(_) => Err(format!("{what} are not a whole number of f64")),
    }
}

/// Decodes `text` (little-endian doubles in standard base64, padded) into `out`, which
/// holds exactly as many values as [`decoded_count`] gives, straight into its memory. As
/// strict as the `base64` crate's `STANDARD` (padding only at the end, no stray bits), whose
/// words, with the offset, a refusal gives.
fn decode_into(text: &str, what: &str, out: &mut [f64]) -> Result<(), String> {
    let bytes: &mut [u8] = bytemuck::cast_slice_mut(out);
    let expected = bytes.len();
    // The decoder's own count first: it panics on a buffer shorter than it (a text with
    // padding inside counts otherwise than `decoded_count` does).
    let fits = base64_simd::STANDARD
        .decoded_length(text.as_bytes())
        .is_ok_and(|m| m == expected);
    let decoded = fits
        && base64_simd::STANDARD
            .decode(text.as_bytes(), Out::from_slice(bytes))
            .is_ok();
    if !decoded {
        return Err(STANDARD.decode(text).err().map_or_else(
            || format!("{what} are not base64"),
            |e| format!("{what} are not base64: {e}"),
        ));
    }
    for v in out.iter_mut() {
        // The bytes are little-endian: a no-op where the machine is too.
        *v = f64::from_le_bytes(v.to_ne_bytes());
    }
    Ok(())
}

/// Refuses `values` unless every one is finite; `what` names them in the message.
fn all_finite(values: &[f64], what: &str) -> Result<(), String> {
    match values.iter().find(|v| !v.is_finite()) {
        Some(v) => Err(format!("{what} hold {v}")),
        None => Ok(()),
    }
}

impl Encoded<'_> {
    /// The number of doubles held, or why the text or bytes cannot hold a whole number.
    fn count(&self, what: &str) -> Result<usize, String> {
        match self {
            Encoded::Base64(text) => decoded_count(text, what),
            Encoded::Raw(bytes) if bytes.len().is_multiple_of(8) => Ok(bytes.len() / 8),
            Encoded::Raw(_) => Err(format!("{what} are not a whole number of f64")),
        }
    }

    /// Fills `out` (exactly [`count`](Encoded::count) values) with the finite doubles
    /// held; `what` names them in the message of what is refused (not base64, not
    /// finite).
    fn fill(&self, what: &str, out: &mut [f64]) -> Result<(), String> {
        match self {
            Encoded::Base64(text) => decode_into(text, what, out)?,
            Encoded::Raw(bytes) => {
                for (v, b) in out.iter_mut().zip(bytes.chunks_exact(8)) {
                    *v = f64::from_le_bytes(b.try_into().expect("chunks of 8"));
                }
            }
        }
        all_finite(out, what)
    }

    /// The finite doubles held (see [`fill`](Encoded::fill)).
    fn values(&self, what: &str) -> Result<Vec<f64>, String> {
        let mut values = vec![0.0; self.count(what)?];
        self.fill(what, &mut values)?;
        Ok(values)
    }
}

/// The finite doubles of `text` (little-endian, standard base64), for the tests.
#[cfg(test)]
fn decode(text: &str, what: &str) -> Result<Vec<f64>, String> {
    Encoded::Base64(Cow::Borrowed(text)).values(what)
}

/// The most values of a packed symmetric matrix read back (a state's limit on parameters^2).
const MAX_MATRIX_VALUES: usize = 1 << 27;

/// The side n of a square matrix of `len` values, if `len` is a square.
fn side(len: usize) -> Option<usize> {
    let n = (len as f64).sqrt().round() as usize;
    (n * n == len).then_some(n)
}

/// Writes the n x n symmetric matrix `m` packed. Only the lower triangle is written:
/// symmetry is the caller's invariant.
///
/// # Errors
/// A matrix that is not square; the serializer's own.
pub fn serialize<S: Serializer>(m: &[f64], s: S) -> Result<S::Ok, S::Error> {
    let n = side(m.len()).ok_or_else(|| serde::ser::Error::custom("matrix is not square"))?;
    let runs = (0..n).map(|i| &m[i * n..=i * n + i]);
    serialize_runs(runs, n * (n + 1) / 2, SYMMETRIC_KEYS, s)
}

/// The xxh3-128 of the n x n symmetric matrix `m`'s packed bytes (its lower triangle row by
/// row as little-endian doubles: what [`serialize`] writes, base64 aside), as 32 hex
/// digits: in Python, `xxhash.xxh3_128_hexdigest(base64.b64decode(s))` of the file's text.
pub(crate) fn lower_xxh3(m: &[f64], n: usize) -> String {
    let mut hasher = xxhash_rust::xxh3::Xxh3::new();
    for i in 0..n {
        let row = &m[i * n..=i * n + i];
        // The row's memory is its little-endian bytes where the machine is little-endian.
        #[cfg(target_endian = "little")]
        hasher.update(bytemuck::cast_slice(row));
        #[cfg(not(target_endian = "little"))]
        hasher.update(
            &row.iter()
                .flat_map(|v| v.to_le_bytes())
                .collect::<Vec<u8>>(),
        );
    }
    format!("{:032x}", hasher.digest128())
}

/// Whether `fingerprint` (a state's `covariance_definite_xxh3`, if it has one) is
/// [`lower_xxh3`] of the n x n matrix `m`: false without one or for a matrix of another
/// size; an error for one that is not 32 lowercase hex digits.
pub(crate) fn matches_lower_xxh3(
    fingerprint: Option<&str>,
    m: &[f64],
    n: usize,
) -> Result<bool, &'static str> {
    let Some(h) = fingerprint else {
        return Ok(false);
    };
    if h.len() != 32 || !h.bytes().all(|b| matches!(b, b'0'..=b'9' | b'a'..=b'f')) {
        return Err("covariance_definite_xxh3 must be 32 lowercase hex digits");
    }
    Ok(m.len() == n * n && h == lower_xxh3(m, n))
}

/// Reads a packed matrix (or a full JSON array) back into n x n values.
///
/// # Errors
/// Text that is not base64 or not a whole number of doubles, a count that is no triangle
/// n(n+1)/2, a value that is not finite, or an array of another type.
pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<f64>, D::Error> {
    let packed = match Stored::deserialize(d)? {
        Stored::Full(values) => return Ok(values),
        Stored::Packed(p) => p,
    };
    let what = "the packed matrix's values";
    let count = packed.count(what).map_err(D::Error::custom)?;
    // count = n(n+1)/2  <=>  n = (sqrt(8 count + 1) - 1) / 2.
    let n = ((((8 * count + 1) as f64).sqrt() - 1.0) / 2.0).round() as usize;
    if n * (n + 1) / 2 != count {
        return Err(D::Error::custom(format!(
            "the packed matrix holds {count} values, not a triangle n(n+1)/2"
        )));
    }
    // The states' own limit (parameters^2 at most 2^27 values), before n x n is allocated.
    if n.checked_mul(n)
        .is_none_or(|values| values > MAX_MATRIX_VALUES)
    {
        return Err(D::Error::custom(format!(
            "the packed matrix is {n} x {n}, above the {MAX_MATRIX_VALUES} values a state holds"
        )));
    }
    // The lower triangle, row by row, decoded into the matrix's last n(n+1)/2 places, then
    // each row moved to its own place in turn. Row i moves from n^2 - n(n+1)/2 + i(i+1)/2 to
    // i n, which is (n-i)(n-i-1)/2 >= 0 places earlier, and ends no later than row i+1
    // begins: no row is overwritten before it is moved. The upper triangle, left as it
    // was, is then mirrored from the lower.
    let mut m = vec![0.0; n * n];
    let tail = n * n - count;
    packed
        .fill(what, &mut m[tail..])
        .map_err(D::Error::custom)?;
    for i in 0..n {
        let from = tail + i * (i + 1) / 2;
        m.copy_within(from..=from + i, i * n);
    }
    crate::linalg::mirror_rows(&mut m, n);
    Ok(m)
}

#[cfg(test)]
mod tests {
    #[derive(serde::Serialize, serde::Deserialize, PartialEq, Debug)]
    struct Holder {
        #[serde(with = "super")]
        m: Vec<f64>,
    }

    #[test]
    fn round_trips_bit_for_bit_and_reads_the_full_form() {
        let m = vec![
            2.0,
            0.1 + 0.2,
            -1e-300,
            0.1 + 0.2,
            5e300,
            1.0 / 3.0,
            -1e-300,
            1.0 / 3.0,
            7.0,
        ];
        let h = Holder { m: m.clone() };
        let text = serde_json::to_string(&h).unwrap();
        assert!(text.contains("lower_f64le_base64"), "{text}");
        let back: Holder = serde_json::from_str(&text).unwrap();
        assert_eq!(back, h);
        let full: Holder = serde_json::from_value(serde_json::json!({ "m": m })).unwrap();
        assert_eq!(full, h);
    }

    #[test]
    fn blocks_join_into_the_whole_base64() {
        // Lengths on both sides of a block (3,072 doubles), and several blocks.
        for count in [0, 1, 3, 383, 3071, 3072, 3073, 6144, 7000] {
            let values: Vec<f64> = (0..count).map(|i| (i as f64).sin() * 1e3).collect();
            let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
            let whole = base64::Engine::encode(&super::STANDARD, &bytes);
            assert_eq!(super::encode(std::iter::once(&values[..])), whole);
            let back = super::decode(&whole, "v").unwrap();
            assert_eq!(back.len(), count);
            assert!(
                back.iter()
                    .zip(&values)
                    .all(|(a, b)| a.to_bits() == b.to_bits())
            );
        }
        // Runs of uneven lengths (the rows of a lower triangle) join as one vector does:
        // within one block, and over several (100 rows, 5,050 values: blocks of 3,072).
        for rows in [44, 100] {
            let count = rows * (rows + 1) / 2;
            let values: Vec<f64> = (0..count).map(|i| (i as f64).cos()).collect();
            let runs = (0..rows).map(|i| &values[i * (i + 1) / 2..(i + 1) * (i + 2) / 2]);
            let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
            let whole = base64::Engine::encode(&super::STANDARD, &bytes);
            assert_eq!(super::encode(runs.clone()), whole, "{rows} rows");
            let raw = super::json_strings_raw(|| {
                let mut s = serde_json::Serializer::new(Vec::new());
                super::serialize_runs(runs, count, super::SYMMETRIC_KEYS, &mut s).unwrap();
                String::from_utf8(s.into_inner()).unwrap()
            });
            assert_eq!(
                raw,
                format!("{{\"lower_f64le_base64\":\"{whole}\"}}"),
                "{rows} rows"
            );
        }
        // Padding inside the text (here where a block of encoding would end) is refused
        // as the base64 crate refuses it.
        let block = "A".repeat(super::BLOCK_CHARS - 4) + "AA==";
        let text = block + &"A".repeat(8);
        assert!(base64::Engine::decode(&super::STANDARD, &text).is_err());
        let e = super::decode(&text, "v").unwrap_err();
        assert!(e.contains("not base64"), "{e}");
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(2000))]
        /// The SIMD decoder accepts exactly what the `base64` crate's `STANDARD` accepts
        /// (as a whole number of doubles), with the same values: texts of base64's
        /// alphabet, padding and a few strays, valid ones among them (encoded bytes, one
        /// character changed or not).
        #[test]
        fn decoding_is_as_strict_as_the_base64_crate(
            bytes in proptest::collection::vec(proptest::prelude::any::<u8>(), 0..100),
            change in proptest::option::of((0usize..200, proptest::sample::select(
                b"AQgw+/=- \nz9".to_vec()))),
        ) {
            let mut text = base64::Engine::encode(&super::STANDARD, &bytes).into_bytes();
            if let Some((at, to)) = change && !text.is_empty() {
                let at = at % text.len();
                text[at] = to;
            }
            let text = String::from_utf8(text).unwrap();
            let reference = base64::Engine::decode(&super::STANDARD, &text)
                .ok()
                .filter(|b| b.len() % 8 == 0);
            match (super::decode(&text, "v"), reference) {
                (Ok(values), Some(b)) => {
                    let back: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
                    let finite = b.chunks_exact(8)
                        .all(|c| f64::from_le_bytes(c.try_into().unwrap()).is_finite());
                    proptest::prop_assert!(finite);
                    proptest::prop_assert_eq!(back, b);
                }
                (Err(e), Some(b)) => {
                    // Only a value that is not finite is refused among valid texts.
                    proptest::prop_assert!(e.contains(" hold "), "{e}: {b:?}");
                }
                (Ok(values), None) => {
                    proptest::prop_assert!(false, "accepted {text:?} as {values:?}");
                }
                (Err(_), None) => {}
            }
        }
    }

    /// Inside `json_strings_raw` serde_json writes the same text, through a RawValue.
    #[test]
    fn raw_json_strings_are_the_same_text() {
        for n in [0, 1, 5, 90] {
            let mut m = vec![0.0; n * n];
            for i in 0..n {
                for j in 0..=i {
                    let v = ((i * 31 + j) as f64).sin() / 7.0;
                    m[i * n + j] = v;
                    m[j * n + i] = v;
                }
            }
            let h = Holder { m };
            let plain = serde_json::to_string(&h).unwrap();
            let raw = super::json_strings_raw(|| serde_json::to_string(&h)).unwrap();
            assert_eq!(raw, plain);
            assert!(!super::writing_json(), "the flag is restored");
        }
        // A dense vector is encoded from its own memory: the same text as the base64
        // crate's of its bytes, on both sides of a block and over several.
        #[derive(serde::Serialize)]
        struct Dense {
            #[serde(with = "super::dense")]
            v: Vec<f64>,
        }
        for count in [0, 1, 2, 3071, 3072, 3073, 7000] {
            let v: Vec<f64> = (0..count).map(|i| (i as f64 * 0.37).tan()).collect();
            let bytes: Vec<u8> = v.iter().flat_map(|x| x.to_le_bytes()).collect();
            let expected = format!(
                "{{\"v\":{{\"f64le_base64\":\"{}\"}}}}",
                base64::Engine::encode(&super::STANDARD, &bytes)
            );
            let h = Dense { v };
            let raw = super::json_strings_raw(|| serde_json::to_string(&h)).unwrap();
            assert_eq!(raw, expected, "{count} values");
            assert_eq!(
                serde_json::to_string(&h).unwrap(),
                expected,
                "{count} values"
            );
        }
    }

    /// Padding before the last character: twelve characters that once counted as one
    /// double, and made the SIMD decoder panic on a buffer of eight bytes.
    #[test]
    fn padding_inside_is_refused_without_a_panic() {
        for text in [
            "AAAAAAAAAA=A",
            "AAAAAAAAAA==AAAA",
            "AAAAAAAAAAA=AAAA",
            "=AAAAAAAAAAA",
        ] {
            let e = super::decode(text, "v").unwrap_err();
            assert!(
                e.contains("not base64") || e.contains("whole number"),
                "{text}: {e}"
            );
        }
    }

    /// A writer handed to serde_json inside `json_strings_raw` through `Unflagged` may
    /// serialise packed values of its own in another format: they come out as anywhere
    /// else (without `Unflagged`, CBOR would receive serde_json's RawValue).
    #[test]
    fn a_writer_inside_serialises_as_anywhere_else() {
        struct Tee {
            text: Vec<u8>,
            round_trips: bool,
        }
        impl std::io::Write for Tee {
            fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
                let h = Holder { m: vec![2.0] };
                let cbor = minicbor_serde::to_vec(&h).unwrap();
                let back: Result<Holder, _> = minicbor_serde::from_slice(&cbor);
                self.round_trips &= back.is_ok_and(|b| b == h);
                self.text.extend_from_slice(buf);
                Ok(buf.len())
            }
            fn flush(&mut self) -> std::io::Result<()> {
                Ok(())
            }
        }
        let h = Holder {
            m: vec![1.0, 0.5, 0.5, 3.0],
        };
        let mut tee = Tee {
            text: Vec::new(),
            round_trips: true,
        };
        super::json_strings_raw(|| serde_json::to_writer(super::Unflagged(&mut tee), &h)).unwrap();
        assert!(tee.round_trips);
        assert_eq!(tee.text, serde_json::to_vec(&h).unwrap());
    }

    #[test]
    fn bad_packings_are_errors() {
        let nine_bytes = base64::Engine::encode(&super::STANDARD, [0u8; 9]);
        let two_values = base64::Engine::encode(&super::STANDARD, [0u8; 16]);
        let nan = base64::Engine::encode(&super::STANDARD, f64::NAN.to_le_bytes());
        for s in [
            "not base64!",
            nine_bytes.as_str(),
            two_values.as_str(),
            nan.as_str(),
        ] {
            let v = serde_json::json!({ "m": { "lower_f64le_base64": s } });
            assert!(serde_json::from_value::<Holder>(v).is_err(), "{s}");
        }
    }
}

/// An optional packed matrix (`None` is not written: use it with `default` and
/// `skip_serializing_if = "Option::is_none"`).
pub mod optional {
    use serde::{Deserializer, Serializer};

    /// Writes `Some(m)` as [`super::serialize`] does, `None` as null.
    ///
    /// # Errors
    /// As [`super::serialize`].
    pub fn serialize<S: Serializer>(m: &Option<Vec<f64>>, s: S) -> Result<S::Ok, S::Error> {
        match m {
            Some(m) => super::serialize(m, s),
            None => s.serialize_none(),
        }
    }

    /// Reads a packed matrix (or a full JSON array) into `Some`.
    ///
    /// # Errors
    /// As [`super::deserialize`].
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Option<Vec<f64>>, D::Error> {
        super::deserialize(d).map(Some)
    }
}

/// Any vector of finite f64 (a non-symmetric matrix, such as CMA-ES's eigenvectors B),
/// packed whole: `{"f64le_base64": "..."}`, every value as a little-endian IEEE 754 double
/// in standard base64. Lossless; the caller checks the length.
pub mod dense {
    use serde::de::{Error as _, MapAccess, Visitor};
    use serde::{Deserializer, Serializer};

    /// Writes `values` packed.
    ///
    /// # Errors
    /// Only the serializer's own.
    pub fn serialize<S: Serializer>(values: &[f64], s: S) -> Result<S::Ok, S::Error> {
        super::serialize_runs(std::iter::once(values), values.len(), super::DENSE_KEYS, s)
    }

    /// Reads packed values back; a value that is not finite is an error.
    ///
    /// # Errors
    /// Text that is not base64, not a whole number of doubles, or a value that is not
    /// finite.
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<f64>, D::Error> {
        struct DenseVisitor;
        impl<'de> Visitor<'de> for DenseVisitor {
            type Value = super::Encoded<'de>;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str(r#"{"f64le_base64": "..."} or {"f64le": bytes}"#)
            }
            fn visit_map<A: MapAccess<'de>>(self, map: A) -> Result<Self::Value, A::Error> {
                super::read_encoded(map, super::DENSE_KEYS)
            }
        }
        let packed = d.deserialize_map(DenseVisitor)?;
        packed.values("the packed values").map_err(D::Error::custom)
    }

    #[cfg(test)]
    mod tests {
        #[derive(serde::Serialize, serde::Deserialize, PartialEq, Debug)]
        struct Holder {
            #[serde(with = "super")]
            v: Vec<f64>,
        }

        #[test]
        fn round_trips_bit_for_bit_and_refuses_bad_packings() {
            let h = Holder {
                v: vec![0.1 + 0.2, -0.0, 5e-324, -1e300, 1.0 / 3.0],
            };
            let text = serde_json::to_string(&h).unwrap();
            assert!(text.contains("\"f64le_base64\""), "{text}");
            let back: Holder = serde_json::from_str(&text).unwrap();
            let bits = |h: &Holder| h.v.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&back), bits(&h));
            let nine = base64::Engine::encode(&super::super::STANDARD, [0u8; 9]);
            let inf = base64::Engine::encode(&super::super::STANDARD, f64::INFINITY.to_le_bytes());
            for s in ["not base64!", nine.as_str(), inf.as_str()] {
                let v = serde_json::json!({ "v": { "f64le_base64": s } });
                assert!(serde_json::from_value::<Holder>(v).is_err(), "{s}");
            }
        }
    }
}
