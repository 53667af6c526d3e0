//! Serialized FMU states: a pointer-free, versioned, little-endian byte blob.
//!
//! Layout (all integers little-endian):
//!
//! | bytes | content |
//! |---|---|
//! | 8 | magic `FMI2RSST` |
//! | 4 | layer format version ([`FORMAT_VERSION`]) |
//! | 4 + n | GUID of the model description (length, UTF-8 bytes) |
//! | 4 | the model's `STATE_VERSION` |
//! | 4 + m | layer part: state machine state, time, experiment settings |
//! | 4 + k | model part: whatever `Model::save_state` wrote |
//! | 8 | FNV-1a 64 checksum of everything before |
//!
//! A blob of another model (GUID), another layout (versions), a truncated or corrupted one
//! (lengths, checksum) is refused before anything of the instance is changed.

use std::fmt;

/// Magic bytes at the start of every blob.
pub const MAGIC: &[u8; 8] = b"FMI2RSST";
/// Version of the layer's layout; bump on any change to the table above or the layer part.
pub const FORMAT_VERSION: u32 = 1;

/// Why a blob was refused.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum StateError {
    Truncated { needed: usize, available: usize },
    BadMagic,
    FormatVersion { found: u32, expected: u32 },
    ForeignModel { found: String, expected: String },
    ModelVersion { found: u32, expected: u32 },
    Checksum,
    TrailingBytes(usize),
    Invalid(String),
}

impl fmt::Display for StateError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            StateError::Truncated { needed, available } => {
                write!(
                    f,
                    "serialized state is truncated (needed {needed} more bytes, {available} left)"
                )
            }
            StateError::BadMagic => {
                f.write_str("not a serialized state of this FMU layer (bad magic bytes)")
            }
            StateError::FormatVersion { found, expected } => {
                write!(f, "serialized state has layout version {found}, this FMU reads version {expected}")
            }
            StateError::ForeignModel { found, expected } => {
                write!(f, "serialized state belongs to the model with GUID {found}, this FMU is {expected}")
            }
            StateError::ModelVersion { found, expected } => {
                write!(f, "serialized state has model state version {found}, this FMU reads version {expected}")
            }
            StateError::Checksum => {
                f.write_str("serialized state is corrupted (checksum mismatch)")
            }
            StateError::TrailingBytes(n) => {
                write!(f, "serialized state has {n} unexpected trailing bytes")
            }
            StateError::Invalid(msg) => write!(f, "serialized state is invalid: {msg}"),
        }
    }
}

/// Appends little-endian values to a byte buffer.
#[derive(Default, Debug)]
pub struct StateWriter {
    buf: Vec<u8>,
}

impl StateWriter {
    pub fn new() -> Self {
        Self::default()
    }
    pub fn put_u8(&mut self, v: u8) {
        self.buf.push(v);
    }
    pub fn put_bool(&mut self, v: bool) {
        self.buf.push(v as u8);
    }
    pub fn put_u32(&mut self, v: u32) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    pub fn put_i32(&mut self, v: i32) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    pub fn put_u64(&mut self, v: u64) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    pub fn put_f64(&mut self, v: f64) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    pub fn put_f64s(&mut self, vs: &[f64]) {
        for &v in vs {
            self.put_f64(v);
        }
    }
    /// A length-prefixed byte string.
    pub fn put_bytes(&mut self, v: &[u8]) {
        self.put_u32(u32::try_from(v.len()).expect("state part larger than 4 GiB"));
        self.buf.extend_from_slice(v);
    }
    pub fn len(&self) -> usize {
        self.buf.len()
    }
    pub fn is_empty(&self) -> bool {
        self.buf.is_empty()
    }
    pub fn into_bytes(self) -> Vec<u8> {
        self.buf
    }
}

/// Reads little-endian values, refusing to read past the end.
#[derive(Debug)]
pub struct StateReader<'a> {
    data: &'a [u8],
}

impl<'a> StateReader<'a> {
    pub fn new(data: &'a [u8]) -> Self {
        StateReader { data }
    }
    fn take(&mut self, n: usize) -> Result<&'a [u8], StateError> {
        if self.data.len() < n {
            return Err(StateError::Truncated {
                needed: n,
                available: self.data.len(),
            });
        }
        let (head, tail) = self.data.split_at(n);
        self.data = tail;
        Ok(head)
    }
    fn array<const N: usize>(&mut self) -> Result<[u8; N], StateError> {
        let mut a = [0; N];
        a.copy_from_slice(self.take(N)?);
        Ok(a)
    }
    pub fn get_u8(&mut self) -> Result<u8, StateError> {
        Ok(self.take(1)?[0])
    }
    pub fn get_bool(&mut self) -> Result<bool, StateError> {
        match self.get_u8()? {
            0 => Ok(false),
            1 => Ok(true),
            b => Err(StateError::Invalid(format!("boolean byte {b}"))),
        }
    }
    pub fn get_u32(&mut self) -> Result<u32, StateError> {
        Ok(u32::from_le_bytes(self.array()?))
    }
    pub fn get_i32(&mut self) -> Result<i32, StateError> {
        Ok(i32::from_le_bytes(self.array()?))
    }
    pub fn get_u64(&mut self) -> Result<u64, StateError> {
        Ok(u64::from_le_bytes(self.array()?))
    }
    pub fn get_f64(&mut self) -> Result<f64, StateError> {
        Ok(f64::from_le_bytes(self.array()?))
    }
    pub fn get_f64s(&mut self, out: &mut [f64]) -> Result<(), StateError> {
        for v in out {
            *v = self.get_f64()?;
        }
        Ok(())
    }
    pub fn get_bytes(&mut self) -> Result<&'a [u8], StateError> {
        let n = self.get_u32()? as usize;
        self.take(n)
    }
    pub fn remaining(&self) -> usize {
        self.data.len()
    }
    /// Fails unless everything was read: a longer blob is a different layout.
    pub fn finish(self) -> Result<(), StateError> {
        if self.data.is_empty() {
            Ok(())
        } else {
            Err(StateError::TrailingBytes(self.data.len()))
        }
    }
}

/// The parts of a blob after the header checks.
#[derive(Debug)]
pub struct BlobParts<'a> {
    pub layer: &'a [u8],
    pub model: &'a [u8],
}

/// Assembles a blob from the layer part and the model part.
pub fn encode(guid: &str, model_version: u32, layer: &[u8], model: &[u8]) -> Vec<u8> {
    let mut w = StateWriter::new();
    w.buf.extend_from_slice(MAGIC);
    w.put_u32(FORMAT_VERSION);
    w.put_bytes(guid.as_bytes());
    w.put_u32(model_version);
    w.put_bytes(layer);
    w.put_bytes(model);
    let sum = fnv1a64(&w.buf);
    w.put_u64(sum);
    w.into_bytes()
}

/// Checks the header and the checksum and splits a blob into its parts.
pub fn decode<'a>(
    blob: &'a [u8],
    guid: &str,
    model_version: u32,
) -> Result<BlobParts<'a>, StateError> {
    let mut r = StateReader::new(blob);
    if r.take(MAGIC.len())? != MAGIC {
        return Err(StateError::BadMagic);
    }
    let format = r.get_u32()?;
    if format != FORMAT_VERSION {
        return Err(StateError::FormatVersion {
            found: format,
            expected: FORMAT_VERSION,
        });
    }
    let found_guid = r.get_bytes()?;
    if found_guid != guid.as_bytes() {
        return Err(StateError::ForeignModel {
            found: String::from_utf8_lossy(found_guid).into_owned(),
            expected: guid.to_owned(),
        });
    }
    let version = r.get_u32()?;
    if version != model_version {
        return Err(StateError::ModelVersion {
            found: version,
            expected: model_version,
        });
    }
    let layer = r.get_bytes()?;
    let model = r.get_bytes()?;
    let body_len = blob.len() - r.remaining();
    let sum = r.get_u64()?;
    r.finish()?;
    if sum != fnv1a64(&blob[..body_len]) {
        return Err(StateError::Checksum);
    }
    Ok(BlobParts { layer, model })
}

/// FNV-1a, 64 bit: enough to catch corruption (it is not a defence against forgery, and does
/// not need to be: the blob comes from the importer that owns the process).
pub fn fnv1a64(data: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in data {
        h ^= b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_refusals() {
        let blob = encode("{g}", 7, &[1, 2, 3], &[4, 5]);
        let parts = decode(&blob, "{g}", 7).unwrap();
        assert_eq!(parts.layer, &[1, 2, 3]);
        assert_eq!(parts.model, &[4, 5]);
        for n in 0..blob.len() {
            assert!(
                decode(&blob[..n], "{g}", 7).is_err(),
                "truncated to {n} accepted"
            );
        }
        assert!(matches!(
            decode(&blob, "{h}", 7),
            Err(StateError::ForeignModel { .. })
        ));
        assert!(matches!(
            decode(&blob, "{g}", 8),
            Err(StateError::ModelVersion { .. })
        ));
        let mut bad = blob.clone();
        let last_model_byte = bad.len() - 9;
        bad[last_model_byte] ^= 0xff;
        assert_eq!(decode(&bad, "{g}", 7).unwrap_err(), StateError::Checksum);
        let mut longer = blob.clone();
        longer.push(0);
        assert!(decode(&longer, "{g}", 7).is_err());
        let mut magic = blob;
        magic[0] = b'X';
        assert_eq!(decode(&magic, "{g}", 7).unwrap_err(), StateError::BadMagic);
    }

    #[test]
    fn reader_refuses_to_read_past_the_end() {
        let mut r = StateReader::new(&[1, 2, 3]);
        assert!(r.get_u32().is_err());
        assert_eq!(r.get_u8().unwrap(), 1);
    }
}
