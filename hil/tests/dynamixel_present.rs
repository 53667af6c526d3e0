//! The per-cycle read of Present Current, Velocity and Position (`servos.present`), pure: the
//! Sync Read and Fast Sync Read requests of 126/10 byte for byte, a 10-byte reply decoded into
//! position, velocity and current with their signs and the joint's direction, and the bus budget
//! with the longer replies.
//!
//! The golden bytes are computed from the Protocol 2.0 rules (e-Manual "DYNAMIXEL Protocol 2.0":
//! header FF FF FD 00, ID, LEN = parameters + 3 little-endian, instruction, parameters, CRC-16
//! polynomial 0x8005 over everything before it, little-endian), not copied from a document: the
//! e-Manual has no example of this read. `crc_rules_reproduce_the_emanual` checks the bitwise
//! CRC below against the e-Manual's own Sync Read and Fast Sync Read examples (CE FA, 20 F2) and
//! against the crate's table-driven CRC, so the vectors here rest on the same ground as those.

use std::f64::consts::TAU;

use uvms_hil::config::JointLimits;
use uvms_hil::devices::JointMap;
use uvms_hil::dynamixel::budget::{BudgetError, BusCycle, ReadKind};
use uvms_hil::dynamixel::control_table::{self as ct, PresentSpan, PresentState};
use uvms_hil::dynamixel::crc::crc16;
use uvms_hil::dynamixel::decoder::StreamDecoder;
use uvms_hil::dynamixel::fast_sync;
use uvms_hil::dynamixel::packet;
use uvms_hil::dynamixel::transaction::SyncReadPlan;

/// CRC-16 (polynomial 0x8005, initial 0, no reflection), bit by bit as the e-Manual's
/// `update_crc` describes it, independent of the crate's table.
fn crc_bitwise(data: &[u8]) -> u16 {
    let mut crc: u16 = 0;
    for &b in data {
        crc ^= u16::from(b) << 8;
        for _ in 0..8 {
            crc = if crc & 0x8000 != 0 {
                (crc << 1) ^ 0x8005
            } else {
                crc << 1
            };
        }
    }
    crc
}

/// Whether the last two bytes of `p` are the CRC of the rest, little-endian.
fn crc_ok(p: &[u8]) -> bool {
    let (body, crc) = p.split_at(p.len() - 2);
    crc_bitwise(body).to_le_bytes() == crc
}

/// Sync Read (0x82) of 126, 10 bytes, from IDs 1, 2, 3: LEN = 4 + 3 + 3 = 10.
const SYNC_READ_126_10: [u8; 17] = [
    0xFF, 0xFF, 0xFD, 0x00, // header
    0xFE, // broadcast ID
    0x0A, 0x00, // LEN 10
    0x82, // Sync Read
    0x7E, 0x00, // address 126
    0x0A, 0x00, // 10 bytes
    0x01, 0x02, 0x03, // IDs
    0x59, 0x1B, // CRC 0x1B59
];

/// Fast Sync Read (0x8A) of the same.
const FAST_SYNC_READ_126_10: [u8; 17] = [
    0xFF, 0xFF, 0xFD, 0x00, 0xFE, 0x0A, 0x00, 0x8A, 0x7E, 0x00, 0x0A, 0x00, 0x01, 0x02, 0x03, 0x69,
    0x9B, // CRC 0x9B69
];

/// ID 2's status packet (0x55) of 10 bytes: Present Current -12 (F4 FF), Present Velocity -300
/// (D4 FE FF FF), Present Position 2079 (1F 08 00 00); LEN = 1 + 10 + 3 = 14.
const STATUS_ID2: [u8; 21] = [
    0xFF, 0xFF, 0xFD, 0x00, 0x02, 0x0E, 0x00, 0x55, 0x00, // error 0
    0xF4, 0xFF, // current -12
    0xD4, 0xFE, 0xFF, 0xFF, // velocity -300
    0x1F, 0x08, 0x00, 0x00, // position 2079
    0xA8, 0xE2, // CRC 0xE2A8
];

fn encoded(build: impl FnOnce(&mut [u8]) -> Result<usize, packet::EncodeError>) -> Vec<u8> {
    let mut buf = [0u8; 256];
    let n = build(&mut buf).expect("encode");
    buf[..n].to_vec()
}

#[test]
fn crc_rules_reproduce_the_emanual() {
    // e-Manual §Sync Read: Present Position (132, 4) of ID 1, 2 ends CE FA; §Fast Sync Read:
    // of ID 3, 7, 4 ends 20 F2.
    let sync = [
        0xFF, 0xFF, 0xFD, 0x00, 0xFE, 0x09, 0x00, 0x82, 0x84, 0x00, 0x04, 0x00, 0x01, 0x02, 0xCE,
        0xFA,
    ];
    let fast = [
        0xFF, 0xFF, 0xFD, 0x00, 0xFE, 0x0A, 0x00, 0x8A, 0x84, 0x00, 0x04, 0x00, 0x03, 0x07, 0x04,
        0x20, 0xF2,
    ];
    for p in [
        &sync[..],
        &fast[..],
        &SYNC_READ_126_10,
        &FAST_SYNC_READ_126_10,
        &STATUS_ID2,
    ] {
        assert!(crc_ok(p), "{p:02X?}");
        assert_eq!(crc16(&p[..p.len() - 2]), crc_bitwise(&p[..p.len() - 2]));
    }
}

#[test]
fn the_126_10_requests_byte_for_byte() {
    let span = PresentSpan {
        velocity: true,
        current: true,
    };
    let reg = span.register();
    assert_eq!((reg.address, reg.len), (126, 10));
    assert_eq!(reg, ct::PRESENT_STATE);
    assert_eq!(
        encoded(|b| packet::sync_read(b, reg.address, reg.len, &[1, 2, 3])),
        SYNC_READ_126_10
    );
    assert_eq!(
        encoded(|b| packet::fast_sync_read(b, reg.address, reg.len, &[1, 2, 3])),
        FAST_SYNC_READ_126_10
    );
    // the plan the servo bus builds at start-up sends the same
    for (fast, want) in [(false, SYNC_READ_126_10), (true, FAST_SYNC_READ_126_10)] {
        let plan = SyncReadPlan::<8, 10>::new(reg.address, reg.len, &[1, 2, 3], fast).unwrap();
        assert_eq!(encoded(|b| plan.encode_request(b)), want);
    }
    // position only: the read of before, 132/4; velocity and position: 128/8
    let p = PresentSpan::POSITION.register();
    assert_eq!((p.address, p.len), (132, 4));
    let velocity = PresentSpan {
        velocity: true,
        current: false,
    };
    let v = velocity.register();
    assert_eq!((v.address, v.len), (128, 8));
    let req = encoded(|b| packet::sync_read(b, v.address, v.len, &[1, 2, 3]));
    assert_eq!(
        &req[..15],
        &[
            0xFF, 0xFF, 0xFD, 0x00, 0xFE, 0x0A, 0x00, 0x82, 0x80, 0x00, 0x08, 0x00, 0x01, 0x02,
            0x03
        ]
    );
    assert!(crc_ok(&req));
}

#[test]
fn a_10_byte_reply_decodes_with_signs_and_directions() {
    assert_eq!(
        encoded(|b| packet::status(
            b,
            2,
            0,
            &[0xF4, 0xFF, 0xD4, 0xFE, 0xFF, 0xFF, 0x1F, 0x08, 0x00, 0x00]
        )),
        STATUS_ID2
    );
    let span = PresentSpan {
        velocity: true,
        current: true,
    };
    // through the plan, as the bus takes it
    let mut plan = SyncReadPlan::<8, 10>::new(126, 10, &[1, 2, 3], false).unwrap();
    plan.begin_cycle();
    let mut dec = StreamDecoder::<256>::new();
    dec.push(&STATUS_ID2);
    let pkt = dec.next_packet().unwrap().unwrap();
    assert_eq!(plan.accept(&pkt).unwrap(), 1);
    let data = plan.reply(2).unwrap().data;
    let p = span.decode(data).unwrap();
    assert_eq!(
        p,
        PresentState {
            current: -12,
            velocity: -300,
            position: 2079
        }
    );
    assert_eq!(PresentState::from_bytes(data), Some(p));
    // a reply of another length is not a present state of this span
    assert_eq!(span.decode(&data[..8]), None);
    assert_eq!(PresentSpan::POSITION.decode(data), None);
    // the shorter spans take the end of the same bytes
    assert_eq!(
        PresentSpan::POSITION.decode(&data[6..]),
        Some(PresentState {
            current: 0,
            velocity: 0,
            position: 2079
        })
    );
    let velocity = PresentSpan {
        velocity: true,
        current: false,
    };
    assert_eq!(
        velocity.decode(&data[2..]),
        Some(PresentState {
            current: 0,
            velocity: -300,
            position: 2079
        })
    );

    // at the joint: -300 x 0.229 rpm = -68.7 rpm = -7.194 rad/s; -12 x 2.69 mA = -32.28 mA
    let rad_s = -300.0 * 0.229 * TAU / 60.0;
    let amps = -12.0 * 2.69e-3;
    let limits = JointLimits {
        min: -1.0,
        max: 1.0,
    };
    let plus = JointMap::new(2, 2048, 1, limits);
    let minus = JointMap::new(2, 1000, -1, limits);
    let close = |a: f64, b: f64| (a - b).abs() < 1e-12;
    assert!(close(plus.velocity_rad_s(p.velocity), rad_s));
    assert!(close(plus.current_a(p.current, ct::CURRENT_UNIT_MA), amps));
    // direction -1: both change sign (the offset does not enter)
    assert!(close(minus.velocity_rad_s(p.velocity), -rad_s));
    assert!(close(
        minus.current_a(p.current, ct::CURRENT_UNIT_MA),
        -amps
    ));
    assert!(close(minus.current_a(p.current, 1.34), 12.0 * 1.34e-3));
    assert!(close(
        plus.to_rad(p.position),
        31.0 * TAU / 4096.0 // 2079 - 2048 ticks
    ));
    // the extremes of the registers
    assert!(close(
        plus.current_a(i16::MIN, ct::CURRENT_UNIT_MA),
        -32768.0 * 2.69e-3
    ));
    assert!(plus.velocity_rad_s(i32::MIN).is_finite());

    // Fast Sync Read: the same 10 bytes in a block of the combined reply
    let blocks: [(u8, u8, &[u8]); 2] = [(1, 0, &[0; 10]), (2, 0, data)];
    let mut wire = [0u8; 128];
    let n = fast_sync::encode_reply(&mut wire, 10, &blocks).unwrap();
    let mut plan = SyncReadPlan::<8, 10>::new(126, 10, &[1, 2], true).unwrap();
    plan.begin_cycle();
    let mut dec = StreamDecoder::<256>::new();
    dec.push(&wire[..n]);
    let pkt = dec.next_packet().unwrap().unwrap();
    assert_eq!(plan.accept(&pkt).unwrap(), 2);
    assert_eq!(span.decode(plan.reply(2).unwrap().data), Some(p));
}

#[test]
fn the_budget_counts_the_longer_replies() {
    let cycle = |read_len: usize, read_kind| BusCycle {
        baud: 57_600,
        servos: 3,
        write_len: 4,
        read_len,
        read_kind,
        return_delay_us: 0.0,
        host_turnaround_us: 0.0,
    };
    let len = |s: PresentSpan| usize::from(s.register().len);
    let all = PresentSpan {
        velocity: true,
        current: true,
    };
    // Sync Read, 3 servos: Sync Write 14 + 3 x 5 = 29, request 14 + 3 = 17, replies 3 x (11 +
    // 4) = 45 -> 91 bytes; with 10 bytes the replies are 3 x 21 = 63 -> 109 bytes
    let short = cycle(len(PresentSpan::POSITION), ReadKind::SyncRead).cost();
    let long = cycle(len(all), ReadKind::SyncRead).cost();
    assert_eq!((short.reply_bytes, short.wire_bytes), (45, 91));
    assert_eq!((long.reply_bytes, long.wire_bytes), (63, 109));
    // Fast Sync Read: one reply of 8 + 3 x (10 + 4) = 50 bytes -> 96
    let fast = cycle(len(all), ReadKind::FastSyncRead).cost();
    assert_eq!((fast.reply_bytes, fast.wire_bytes), (50, 96));
    // 109 bytes x 10 bits at 57 600 bps = 18.92 ms, 91 bytes = 15.80 ms: at 45 Hz and 80 % the
    // period allows 17.78 ms, which the position-only read fits and the long read does not
    assert!((long.wire_s - 109e1 / 57_600.0).abs() < 1e-12);
    assert!(cycle(4, ReadKind::SyncRead).check_rate(45.0, 0.8).is_ok());
    match cycle(10, ReadKind::SyncRead).check_rate(45.0, 0.8) {
        Err(BudgetError::TooSlow { cost, .. }) => assert_eq!(cost.wire_bytes, 109),
        other => panic!("{other:?}"),
    }
}
