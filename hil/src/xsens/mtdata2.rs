//! MTData2 (message id 0x36): the measurement message, a sequence of self-describing items.
//!
//! Layout (\[LL\] "MTData2"; \[UM\] §5.3.3): the payload is `N` packets ("items" here), each
//!
//! ```text
//! XDI (2 bytes, big-endian data identifier)   SIZE (1 byte)   DATA[SIZE]
//! ```
//!
//! "if during parsing of the message an unknown Data Identifier is encountered the packet can be
//! skipped using its Size field" (\[UM\] §5.3.3) — which is what [`parse`] does, so a device
//! configured with more outputs than this module knows still works.
//!
//! The XDI's low nibble carries the output format (\[LL\] "Data identifier"; the same masks as the
//! Xsens SDK's `XDI_SubFormatMask` 0x0003 and `XDI_CoordSysMask` 0x000C):
//!
//! | bits 1..0 | precision | bytes per value |
//! |---|---|---|
//! | 0x0 | IEEE-754 float32 | 4 |
//! | 0x1 | fixed point 12.20 (signed, 20 fraction bits) | 4 |
//! | 0x2 | fixed point 16.32 (signed, 32 fraction bits) | 6 |
//! | 0x3 | IEEE-754 float64 | 8 |
//!
//! | bits 3..2 | reference frame of orientation outputs |
//! |---|---|
//! | 0x0 | ENU (East-North-Up, the default) |
//! | 0x4 | NED (North-East-Down) |
//! | 0x8 | NWU (North-West-Up) |
//! | 0xC | reserved: rejected |
//!
//! All multi-byte values are big-endian (\[UM\] §5.7.1). The fixed-point layouts follow the Xsens
//! SDK (`XsMessage_getDataF1220`: a signed 32-bit integer over 2^20; `XsMessage_getDataFP1632`:
//! a 32-bit fraction word followed by a signed 16-bit integer word, together a signed 48-bit
//! integer over 2^32).
//!
//! Units: Euler angles arrive in degrees and are converted to radians here; rate of turn is
//! rad/s and acceleration m/s² as sent (\[LL\] "MTData2" unit column). Everything in
//! [`MtData2`] is SI.

use super::frame::{EncodeError, FrameBuf, MAX_PAYLOAD};
use super::messages::mid;
use thiserror::Error;

/// Data identifiers (\[LL\] "MTData2"; values as the Xsens SDK's `XDI_*` constants).
pub mod xdi {
    /// 16-bit packet counter, incremented for every MTData2 message.
    pub const PACKET_COUNTER: u16 = 0x1020;
    /// Sample time of the output, in ticks of the device's 10 kHz clock (32 bits, wraps). (The
    /// MTi's published sample decodes agree: SampleTimeFine 24455074 next to SampleTimeCoarse
    /// 2445 s in the `xsens-mti` crate's README; the Xsens DOT, not an MTi, uses 1 MHz.)
    pub const SAMPLE_TIME_FINE: u16 = 0x1060;
    /// Orientation as a unit quaternion (q0 scalar first), float format in the low nibble.
    pub const QUATERNION: u16 = 0x2010;
    /// Orientation as Euler angles roll, pitch, yaw in degrees, float format in the low nibble.
    pub const EULER_ANGLES: u16 = 0x2030;
    /// Calibrated acceleration (specific force) in the sensor frame, m/s².
    pub const ACCELERATION: u16 = 0x4020;
    /// Calibrated rate of turn in the sensor frame, rad/s.
    pub const RATE_OF_TURN: u16 = 0x8020;
    /// 32-bit status word.
    pub const STATUS_WORD: u16 = 0xE020;

    /// The identifier without its format nibble (group and type).
    pub const TYPE_MASK: u16 = 0xFFF0;
    /// Precision bits of the format nibble.
    pub const PRECISION_MASK: u16 = 0x0003;
    /// Reference-frame bits of the format nibble.
    pub const COORD_MASK: u16 = 0x000C;
    /// ENU reference frame (default).
    pub const COORD_ENU: u16 = 0x0000;
    /// NED reference frame.
    pub const COORD_NED: u16 = 0x0004;
    /// NWU reference frame.
    pub const COORD_NWU: u16 = 0x0008;
    /// float32 precision (default).
    pub const FLOAT32: u16 = 0x0000;
    /// Fixed point 12.20.
    pub const FP1220: u16 = 0x0001;
    /// Fixed point 16.32.
    pub const FP1632: u16 = 0x0002;
    /// float64.
    pub const FLOAT64: u16 = 0x0003;
}

/// Number representation of a real-valued item (XDI bits 1..0).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Precision {
    /// IEEE-754 single, 4 bytes.
    Float32,
    /// Signed fixed point with 20 fraction bits, 4 bytes.
    Fp1220,
    /// Signed fixed point with 32 fraction bits, 6 bytes.
    Fp1632,
    /// IEEE-754 double, 8 bytes.
    Float64,
}

impl Precision {
    /// The precision an XDI asks for.
    pub const fn of(xdi: u16) -> Self {
        match xdi & xdi::PRECISION_MASK {
            0 => Self::Float32,
            1 => Self::Fp1220,
            2 => Self::Fp1632,
            _ => Self::Float64,
        }
    }

    /// Bytes per value on the wire.
    pub const fn size(self) -> usize {
        match self {
            Self::Float32 | Self::Fp1220 => 4,
            Self::Fp1632 => 6,
            Self::Float64 => 8,
        }
    }

    /// The XDI bits for this precision.
    pub const fn bits(self) -> u16 {
        match self {
            Self::Float32 => xdi::FLOAT32,
            Self::Fp1220 => xdi::FP1220,
            Self::Fp1632 => xdi::FP1632,
            Self::Float64 => xdi::FLOAT64,
        }
    }

    /// Decodes one value from the first [`size`](Self::size) bytes of `b` (big-endian).
    ///
    /// # Panics
    ///
    /// If `b` is shorter than [`size`](Self::size) (the parser checks item sizes first).
    pub fn decode(self, b: &[u8]) -> f64 {
        match self {
            Self::Float32 => f64::from(f32::from_be_bytes([b[0], b[1], b[2], b[3]])),
            Self::Fp1220 => f64::from(i32::from_be_bytes([b[0], b[1], b[2], b[3]])) / 1_048_576.0,
            Self::Fp1632 => {
                let frac = u32::from_be_bytes([b[0], b[1], b[2], b[3]]);
                let int = i16::from_be_bytes([b[4], b[5]]);
                let raw = (i64::from(int) << 32) | i64::from(frac);
                raw as f64 / 4_294_967_296.0
            }
            Self::Float64 => f64::from_be_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]),
        }
    }

    /// Encodes one value into the first [`size`](Self::size) bytes of `out` (big-endian);
    /// fixed-point values are rounded to the nearest step and saturate at the format's range.
    ///
    /// # Panics
    ///
    /// If `out` is shorter than [`size`](Self::size).
    pub fn encode(self, v: f64, out: &mut [u8]) {
        match self {
            Self::Float32 => out[..4].copy_from_slice(&(v as f32).to_be_bytes()),
            Self::Fp1220 => {
                // `as` saturates (and maps NaN to 0), which is the wanted clamping.
                let raw = (v * 1_048_576.0).round() as i32;
                out[..4].copy_from_slice(&raw.to_be_bytes());
            }
            Self::Fp1632 => {
                const LIM: i64 = 1 << 47;
                let raw = ((v * 4_294_967_296.0).round() as i64).clamp(-LIM, LIM - 1);
                out[..4].copy_from_slice(&((raw & 0xFFFF_FFFF) as u32).to_be_bytes());
                out[4..6].copy_from_slice(&((raw >> 32) as i16).to_be_bytes());
            }
            Self::Float64 => out[..8].copy_from_slice(&v.to_be_bytes()),
        }
    }
}

/// Reference (earth-fixed, local) frame an orientation output is expressed against (XDI bits
/// 3..2). The sensor frame S itself is the same in all three (\[RM\] §4.2.3; the Xsens SDK converts
/// between them by a rotation of the reference frame alone).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum RefFrame {
    /// East-North-Up (default).
    Enu,
    /// North-East-Down.
    Ned,
    /// North-West-Up.
    Nwu,
}

impl RefFrame {
    /// The frame an XDI asks for, or `None` for the reserved value 0xC.
    pub const fn of(xdi: u16) -> Option<Self> {
        match xdi & xdi::COORD_MASK {
            xdi::COORD_ENU => Some(Self::Enu),
            xdi::COORD_NED => Some(Self::Ned),
            xdi::COORD_NWU => Some(Self::Nwu),
            _ => None,
        }
    }

    /// The XDI bits for this frame.
    pub const fn bits(self) -> u16 {
        match self {
            Self::Enu => xdi::COORD_ENU,
            Self::Ned => xdi::COORD_NED,
            Self::Nwu => xdi::COORD_NWU,
        }
    }

    /// +1 if the frame's z axis points up (ENU, NWU), −1 if down (NED).
    pub const fn z_up_sign(self) -> f64 {
        match self {
            Self::Enu | Self::Nwu => 1.0,
            Self::Ned => -1.0,
        }
    }
}

/// Euler angles of the sensor frame S relative to the reference frame, in radians.
///
/// Xsens convention (\[RM\] §4.2.3): aerospace sequence Z-Y'-X'' (yaw, then pitch, then roll), so
/// `R_LS = Rz(yaw) · Ry(pitch) · Rx(roll)`; a positive angle is right-handed about its axis.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Euler {
    /// Rotation about x'', radians.
    pub roll: f64,
    /// Rotation about y', radians, within ±π/2.
    pub pitch: f64,
    /// Rotation about Z, radians.
    pub yaw: f64,
    /// The reference frame (from the XDI).
    pub frame: RefFrame,
    /// The precision it was sent with.
    pub precision: Precision,
}

/// Orientation quaternion `q0 + q1 i + q2 j + q3 k` (q0 scalar) rotating sensor-frame vectors
/// into the reference frame (\[RM\] §4.2.3).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Quaternion {
    /// Scalar part.
    pub q0: f64,
    /// i part.
    pub q1: f64,
    /// j part.
    pub q2: f64,
    /// k part.
    pub q3: f64,
    /// The reference frame (from the XDI).
    pub frame: RefFrame,
    /// The precision it was sent with.
    pub precision: Precision,
}

/// A vector in the sensor frame S.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Vec3 {
    /// x component.
    pub x: f64,
    /// y component.
    pub y: f64,
    /// z component.
    pub z: f64,
    /// The precision it was sent with.
    pub precision: Precision,
}

impl Vec3 {
    /// The components as an array.
    pub fn to_array(self) -> [f64; 3] {
        [self.x, self.y, self.z]
    }
}

/// Status word bits the runner cares about (\[LL\] "StatusWord").
pub mod status {
    /// Self test passed.
    pub const SELF_TEST: u32 = 1 << 0;
    /// The orientation filter's output is valid (\[UM\] §4.13 "Filter Valid").
    pub const FILTER_VALID: u32 = 1 << 1;
}

/// How many item identifiers one packet records (more are counted but not listed).
pub const MAX_LISTED_ITEMS: usize = 32;

/// A small fixed-capacity set of XDIs (no heap).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct XdiList {
    ids: [u16; MAX_LISTED_ITEMS],
    len: usize,
    overflowed: bool,
}

impl Default for XdiList {
    fn default() -> Self {
        Self::new()
    }
}

impl XdiList {
    /// An empty list.
    pub const fn new() -> Self {
        Self {
            ids: [0; MAX_LISTED_ITEMS],
            len: 0,
            overflowed: false,
        }
    }

    /// The identifiers, in order of first insertion.
    pub fn as_slice(&self) -> &[u16] {
        &self.ids[..self.len]
    }

    /// Number of identifiers held.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether the list is empty.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Whether an insertion was refused for lack of room.
    pub fn overflowed(&self) -> bool {
        self.overflowed
    }

    /// Whether `id` is held.
    pub fn contains(&self, id: u16) -> bool {
        self.as_slice().contains(&id)
    }

    /// Adds `id` unless already held; returns false if it did not fit.
    pub fn insert(&mut self, id: u16) -> bool {
        if self.contains(id) {
            return true;
        }
        if self.len == MAX_LISTED_ITEMS {
            self.overflowed = true;
            return false;
        }
        self.ids[self.len] = id;
        self.len += 1;
        true
    }

    /// The members of `self` that `other` lacks.
    pub fn missing_from(&self, other: &XdiList) -> XdiList {
        let mut out = XdiList::new();
        for &id in self.as_slice() {
            if !other.contains(id) {
                out.insert(id);
            }
        }
        out
    }
}

/// Why an MTData2 payload was rejected as a whole.
#[derive(Clone, Copy, Debug, Error, PartialEq, Eq)]
pub enum MtData2Error {
    /// An item header or item data runs past the end of the payload.
    #[error("MTData2 item at byte {offset} runs past the end of the {len}-byte payload")]
    Truncated {
        /// Offset of the item's XDI in the payload.
        offset: usize,
        /// Payload length.
        len: usize,
    },
    /// A known item's size does not match what its XDI format implies.
    #[error("MTData2 item {xdi:#06x} has {size} bytes, expected {expected}")]
    BadSize {
        /// The item's XDI.
        xdi: u16,
        /// Its SIZE field.
        size: usize,
        /// The size its format implies.
        expected: usize,
    },
    /// An orientation item uses the reserved reference-frame bits 0xC.
    #[error("MTData2 item {xdi:#06x} uses the reserved coordinate-system bits 0xC")]
    ReservedCoordinates {
        /// The item's XDI.
        xdi: u16,
    },
    /// An integer item (counter, time, status) has format bits set.
    #[error("MTData2 item {xdi:#06x}: this output has no precision or coordinate variants")]
    UnsupportedFormat {
        /// The item's XDI.
        xdi: u16,
    },
}

/// One raw item of an MTData2 payload.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Item<'a> {
    /// Data identifier.
    pub xdi: u16,
    /// The item's data (SIZE bytes).
    pub data: &'a [u8],
}

/// Iterator over the raw items of an MTData2 payload; stops after the first error.
#[derive(Clone, Debug)]
pub struct Items<'a> {
    payload: &'a [u8],
    at: usize,
    failed: bool,
}

/// The raw items of `payload`, in order.
pub fn items(payload: &[u8]) -> Items<'_> {
    Items {
        payload,
        at: 0,
        failed: false,
    }
}

impl<'a> Iterator for Items<'a> {
    type Item = Result<Item<'a>, MtData2Error>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.failed || self.at >= self.payload.len() {
            return None;
        }
        let p = self.payload;
        let at = self.at;
        let truncated = MtData2Error::Truncated {
            offset: at,
            len: p.len(),
        };
        if p.len() - at < 3 {
            self.failed = true;
            return Some(Err(truncated));
        }
        let xdi = u16::from_be_bytes([p[at], p[at + 1]]);
        let size = usize::from(p[at + 2]);
        let data_at = at + 3;
        if p.len() - data_at < size {
            self.failed = true;
            return Some(Err(truncated));
        }
        self.at = data_at + size;
        Some(Ok(Item {
            xdi,
            data: &p[data_at..data_at + size],
        }))
    }
}

/// The decoded content of one MTData2 message; absent outputs are `None`. SI units.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct MtData2 {
    /// Packet counter (0x1020).
    pub packet_counter: Option<u16>,
    /// Sample time fine (0x1060), ticks of 1/10000 s, wraps at 2^32.
    pub sample_time_fine: Option<u32>,
    /// Euler angles (0x203x), radians.
    pub euler: Option<Euler>,
    /// Orientation quaternion (0x201x).
    pub quaternion: Option<Quaternion>,
    /// Acceleration (0x402x) in the sensor frame S, m/s².
    pub acceleration: Option<Vec3>,
    /// Rate of turn (0x802x) in the sensor frame S, rad/s.
    pub rate_of_turn: Option<Vec3>,
    /// Status word (0xE020).
    pub status_word: Option<u32>,
    /// Items skipped because this module does not decode them.
    pub unknown_items: u32,
    /// Every XDI present, in order (up to [`MAX_LISTED_ITEMS`]).
    pub xdis: XdiList,
}

impl MtData2 {
    /// Sample time fine in seconds (wrapping every 2^32 / 10 kHz ≈ 119 h).
    pub fn sample_time_s(&self) -> Option<f64> {
        self.sample_time_fine.map(|t| f64::from(t) / 10_000.0)
    }

    /// Whether the status word says the orientation filter output is valid.
    pub fn filter_valid(&self) -> Option<bool> {
        self.status_word.map(|s| s & status::FILTER_VALID != 0)
    }
}

fn reals<const N: usize>(item: &Item<'_>) -> Result<([f64; N], Precision), MtData2Error> {
    let precision = Precision::of(item.xdi);
    let size = precision.size();
    if item.data.len() != N * size {
        return Err(MtData2Error::BadSize {
            xdi: item.xdi,
            size: item.data.len(),
            expected: N * size,
        });
    }
    let mut out = [0.0; N];
    for (v, chunk) in out.iter_mut().zip(item.data.chunks_exact(size)) {
        *v = precision.decode(chunk);
    }
    Ok((out, precision))
}

fn ref_frame(xdi: u16) -> Result<RefFrame, MtData2Error> {
    RefFrame::of(xdi).ok_or(MtData2Error::ReservedCoordinates { xdi })
}

fn integer<const N: usize>(item: &Item<'_>) -> Result<[u8; N], MtData2Error> {
    if item.xdi & !xdi::TYPE_MASK != 0 {
        return Err(MtData2Error::UnsupportedFormat { xdi: item.xdi });
    }
    item.data.try_into().map_err(|_| MtData2Error::BadSize {
        xdi: item.xdi,
        size: item.data.len(),
        expected: N,
    })
}

/// Decodes an MTData2 payload (the DATA of a message with id 0x36).
///
/// Unknown items are skipped by their size. A malformed item — truncated, or a known output with
/// a size its format cannot have, or a reserved format — rejects the whole packet: its checksum
/// was fine, so the device and this decoder disagree about the configuration, and a value read
/// under a wrong assumption must not reach the controller.
pub fn parse(payload: &[u8]) -> Result<MtData2, MtData2Error> {
    let mut out = MtData2::default();
    for item in items(payload) {
        let item = item?;
        out.xdis.insert(item.xdi);
        match item.xdi & xdi::TYPE_MASK {
            xdi::PACKET_COUNTER => out.packet_counter = Some(u16::from_be_bytes(integer(&item)?)),
            xdi::SAMPLE_TIME_FINE => {
                out.sample_time_fine = Some(u32::from_be_bytes(integer(&item)?));
            }
            xdi::STATUS_WORD => out.status_word = Some(u32::from_be_bytes(integer(&item)?)),
            xdi::EULER_ANGLES => {
                let frame = ref_frame(item.xdi)?;
                let ([roll, pitch, yaw], precision) = reals::<3>(&item)?;
                out.euler = Some(Euler {
                    roll: roll.to_radians(),
                    pitch: pitch.to_radians(),
                    yaw: yaw.to_radians(),
                    frame,
                    precision,
                });
            }
            xdi::QUATERNION => {
                let frame = ref_frame(item.xdi)?;
                let ([q0, q1, q2, q3], precision) = reals::<4>(&item)?;
                out.quaternion = Some(Quaternion {
                    q0,
                    q1,
                    q2,
                    q3,
                    frame,
                    precision,
                });
            }
            xdi::ACCELERATION | xdi::RATE_OF_TURN => {
                // Sensor-frame outputs: the coordinate bits select the reference frame of
                // orientation outputs only ([LL] revision W: "ENU/NWU/NED mask is available for
                // orientation only"), so they do not change these vectors.
                let ([x, y, z], precision) = reals::<3>(&item)?;
                let v = Some(Vec3 { x, y, z, precision });
                if item.xdi & xdi::TYPE_MASK == xdi::RATE_OF_TURN {
                    out.rate_of_turn = v;
                } else {
                    out.acceleration = v;
                }
            }
            _ => out.unknown_items += 1,
        }
    }
    Ok(out)
}

/// Builds MTData2 payloads into a fixed buffer (for the digital twin and for tests).
#[derive(Clone)]
pub struct MtData2Writer {
    buf: [u8; MAX_PAYLOAD],
    len: usize,
}

impl Default for MtData2Writer {
    fn default() -> Self {
        Self::new()
    }
}

impl core::fmt::Debug for MtData2Writer {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("MtData2Writer")
            .field("payload", &self.payload())
            .finish()
    }
}

impl MtData2Writer {
    /// An empty payload.
    pub fn new() -> Self {
        Self {
            buf: [0; MAX_PAYLOAD],
            len: 0,
        }
    }

    /// The payload so far.
    pub fn payload(&self) -> &[u8] {
        &self.buf[..self.len]
    }

    /// Appends a raw item (data of at most 255 bytes).
    pub fn item(&mut self, xdi: u16, data: &[u8]) -> Result<&mut Self, EncodeError> {
        let need = 3 + data.len();
        if data.len() > 255 || self.len + need > MAX_PAYLOAD {
            return Err(EncodeError::PayloadTooLong {
                len: self.len + need,
            });
        }
        let at = self.len;
        self.buf[at..at + 2].copy_from_slice(&xdi.to_be_bytes());
        self.buf[at + 2] = data.len() as u8;
        self.buf[at + 3..at + need].copy_from_slice(data);
        self.len += need;
        Ok(self)
    }

    /// Appends a real-valued item, each value encoded with the precision the XDI names.
    pub fn reals(&mut self, xdi: u16, values: &[f64]) -> Result<&mut Self, EncodeError> {
        let p = Precision::of(xdi);
        let mut data = [0u8; 255];
        let n = values.len() * p.size();
        if n > data.len() {
            return Err(EncodeError::PayloadTooLong { len: n });
        }
        for (v, chunk) in values.iter().zip(data.chunks_exact_mut(p.size())) {
            p.encode(*v, chunk);
        }
        self.item(xdi, &data[..n])
    }

    /// Appends Euler angles given in **degrees**, as the device sends them.
    pub fn euler_deg(
        &mut self,
        xdi: u16,
        roll: f64,
        pitch: f64,
        yaw: f64,
    ) -> Result<&mut Self, EncodeError> {
        self.reals(xdi, &[roll, pitch, yaw])
    }

    /// Appends a 16-bit item (e.g. the packet counter).
    pub fn u16(&mut self, xdi: u16, v: u16) -> Result<&mut Self, EncodeError> {
        self.item(xdi, &v.to_be_bytes())
    }

    /// Appends a 32-bit item (e.g. sample time fine, status word).
    pub fn u32(&mut self, xdi: u16, v: u32) -> Result<&mut Self, EncodeError> {
        self.item(xdi, &v.to_be_bytes())
    }

    /// The complete MTData2 frame.
    pub fn frame(&self) -> Result<FrameBuf, EncodeError> {
        FrameBuf::new(mid::MTDATA2, self.payload())
    }
}
