"""The twin's servos driven through a real PTY by the official ROBOTIS `dynamixel_sdk`
(PortHandler on the PTY slave, PacketHandler(2.0)), every packet of the exchange recorded on
both sides and checked against this package's independent codec:

- every instruction packet the SDK builds equals what `uvms_twin.dxl` builds for the same call;
- every status packet the twin sends decodes with `uvms_twin.dxl` (CRC, ID, error, data),
  re-encodes to the same bytes, and says what the SDK returned;
- the bytes the twin logged equal the bytes the SDK wrote and read;
- the plant moved by the goal positions written with Sync Write.

The exchange is kept as golden bytes in data/sdk_exchange.json for the Rust codec's tests
(regenerate with UVMS_TWIN_UPDATE_GOLDEN=1).
"""
from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import pytest
from dynamixel_sdk import (COMM_SUCCESS, GroupBulkRead, GroupSyncRead, GroupSyncWrite,
                           PacketHandler)

from conftest import PLANT_FMU, SdkBus, TwinProcess
from uvms_twin import dxl
from uvms_twin.servo import JointMap

GOLDEN = Path(__file__).resolve().parent / "data" / "sdk_exchange.json"
IDS = (1, 2, 3)
SYNC_WRITES = 50
OFFSETS = {1: 60, 2: -40, 3: 25}  # goal = start + offset [ticks]


def sdk_version() -> str:
    try:
        from importlib.metadata import version
        return version("dynamixel-sdk")
    except Exception:  # pragma: no cover
        return "unknown"


class Exchange:
    """Runs SDK calls and records, per call, the bytes written and read by the SDK."""

    def __init__(self, bus: SdkBus):
        self.bus = bus
        self.records = []

    def __call__(self, call: str, fn, expect_inst, **meta):
        mark = self.bus.mark()
        result = fn()
        tx, rx = self.bus.since(mark)
        rec = {"call": call, "sdk_tx": tx, "sdk_rx": rx, "result": result,
               "expect_instruction": expect_inst, **meta}
        self.records.append(rec)
        return result


@pytest.fixture(scope="module")
def exchange(tmp_path_factory):
    if not PLANT_FMU.is_file():
        pytest.skip(f"no plant FMU at {PLANT_FMU}")
    twin = TwinProcess(tmp_path_factory.mktemp("sdk"))
    bus = SdkBus(twin.servo_port)
    ph: PacketHandler = bus.ph
    port = bus.port
    ex = Exchange(bus)
    try:
        start = {}
        for i in IDS:
            ex(f"ping({i})", lambda i=i: ph.ping(port, i), dxl.ping(i))
        ex("read2ByteTxRx(1, 0) model number", lambda: ph.read2ByteTxRx(port, 1, 0),
           dxl.read(1, 0, 2))
        ex("read1ByteTxRx(2, 7) ID", lambda: ph.read1ByteTxRx(port, 2, 7), dxl.read(2, 7, 1))
        ex("read1ByteTxRx(3, 11) operating mode", lambda: ph.read1ByteTxRx(port, 3, 11),
           dxl.read(3, 11, 1))
        for i in IDS:
            r = ex(f"read4ByteTxRx({i}, 132) present position",
                   lambda i=i: ph.read4ByteTxRx(port, i, 132), dxl.read(i, 132, 4))
            start[i] = r[0]
        for i in IDS:
            ex(f"write1ByteTxRx({i}, 9, 0) return delay time 0",
               lambda i=i: ph.write1ByteTxRx(port, i, 9, 0), dxl.write(i, 9, b"\x00"))
        ex("write2ByteTxRx(1, 84, 900) position P gain",
           lambda: ph.write2ByteTxRx(port, 1, 84, 900), dxl.write(1, 84, dxl.le(900, 2)))
        ex("read2ByteTxRx(1, 84)", lambda: ph.read2ByteTxRx(port, 1, 84), dxl.read(1, 84, 2))
        # byte stuffing both ways: FF FF FD 00 into Indirect Data 1..4 and back
        ex("write4ByteTxRx(1, 224, 0x00FDFFFF) stuffed",
           lambda: ph.write4ByteTxRx(port, 1, 224, 0x00FDFFFF),
           dxl.write(1, 224, bytes.fromhex("fffffd00")))
        ex("read4ByteTxRx(1, 224) stuffed", lambda: ph.read4ByteTxRx(port, 1, 224),
           dxl.read(1, 224, 4))
        # ... and the e-Manual's stuffed framing of the same write (the SDK does not stuff:
        # see test_sdk_instructions_equal_our_encoder), sent raw, the reply read by the SDK
        raw = dxl.write(1, 228, bytes.fromhex("fffffd00"))

        def raw_write():
            port.writePort(raw)
            port.setPacketTimeout(11)
            rx, result = ph.rxPacket(port, False)
            return (rx[8] if result == COMM_SUCCESS else None), result

        ex("stuffed write of Indirect Data 5..8 (raw), rxPacket", raw_write, raw, raw=True)
        ex("read4ByteTxRx(1, 228) stuffed", lambda: ph.read4ByteTxRx(port, 1, 228),
           dxl.read(1, 228, 4))
        ex("write4ByteTxRx(1, 132, 0) read-only: Access Error",
           lambda: ph.write4ByteTxRx(port, 1, 132, 0), dxl.write(1, 132, dxl.le(0, 4)))
        # (readTxRx: read4ByteTxRx indexes the empty data of an error reply and raises)
        ex("readTxRx(2, 660, 4) past the table: Access Error",
           lambda: ph.readTxRx(port, 2, 660, 4), dxl.read(2, 660, 4))
        for i in IDS:
            ex(f"write1ByteTxRx({i}, 64, 1) torque on",
               lambda i=i: ph.write1ByteTxRx(port, i, 64, 1), dxl.write(i, 64, b"\x01"))
        ex("read1ByteTxRx(1, 64)", lambda: ph.read1ByteTxRx(port, 1, 64), dxl.read(1, 64, 1))
        goal = {i: start[i] + OFFSETS[i] for i in IDS}
        ex("write4ByteTxRx(1, 116, goal) goal position (Write: no step)",
           lambda: ph.write4ByteTxRx(port, 1, 116, goal[1]),
           dxl.write(1, 116, dxl.le(goal[1], 4)))
        sw = GroupSyncWrite(port, ph, 116, 4)
        for i in IDS:
            assert sw.addParam(i, list(dxl.le(goal[i], 4)))
        sw_inst = dxl.sync_write(116, 4, [(i, dxl.le(goal[i], 4)) for i in IDS])
        t_before = twin.status()["t"]
        for n in range(SYNC_WRITES):
            ex(f"GroupSyncWrite(116, 4).txPacket() #{n + 1}", sw.txPacket, sw_inst,
               golden=(n == 0))
        sr = GroupSyncRead(port, ph, 132, 4)
        for i in IDS:
            sr.addParam(i)
        res = ex("GroupSyncRead(132, 4).txRxPacket()", sr.txRxPacket,
                 dxl.sync_read(132, 4, list(IDS)))
        # (after a reply: the twin has handled every packet before it; Sync Write has none)
        status = twin.status()
        sync_read = {i: sr.getData(i, 132, 4) for i in IDS}
        fr = GroupSyncRead(port, ph, 126, 10)
        for i in IDS:
            fr.addParam(i)
        ex("GroupSyncRead(126, 10).fastSyncRead()", fr.fastSyncRead,
           dxl.sync_read(126, 10, list(IDS), fast=True), fast=10)
        fast_read = {i: (fr.getData(i, 132, 4), fr.getData(i, 128, 4), fr.getData(i, 126, 2))
                     for i in IDS}
        br = GroupBulkRead(port, ph)
        items = [(1, 132, 4), (2, 128, 4), (3, 70, 1)]
        for i, a, n in items:
            assert br.addParam(i, a, n)
        ex("GroupBulkRead.txRxPacket()", br.txRxPacket, dxl.bulk_read(items))
        bulk = {i: br.getData(i, a, n) for i, a, n in items}
        ex("reboot(3)", lambda: ph.reboot(port, 3), dxl.reboot(3))
        ex("read1ByteTxRx(3, 64) torque after reboot", lambda: ph.read1ByteTxRx(port, 3, 64),
           dxl.read(3, 64, 1))
        ex("broadcastPing()", lambda: ph.broadcastPing(port), dxl.ping(dxl.BROADCAST_ID))
        final = twin.status()
        log = twin.log()
    finally:
        bus.close()
        twin.stop()
    return {"records": ex.records, "start": start, "goal": goal, "status": status,
            "t_before": t_before, "sync_read": sync_read, "sync_read_result": res,
            "fast_read": fast_read, "bulk": bulk, "final": final, "log": log}


def decode_replies(rec):
    """The twin's status packets of one call, decoded by uvms_twin.dxl."""
    if rec.get("fast"):
        return [("fast", rec["sdk_rx"])]
    return [("status", p) for p in dxl.split_packets(rec["sdk_rx"])]


def unstuffed(packet: bytes) -> bytes:
    """`packet` framed without byte stuffing (LEN and CRC over the unstuffed bytes)."""
    (p,) = dxl.split_packets(packet)
    return dxl._frame(p.id, bytes((p.instruction,)) + p.params, stuffed=False)


def needs_stuffing(packet: bytes) -> bool:
    return unstuffed(packet) != packet


def test_sdk_instructions_equal_our_encoder(exchange):
    for rec in exchange["records"]:
        ours = rec["expect_instruction"]
        if needs_stuffing(ours) and not rec.get("raw"):
            # KNOWN SDK DEVIATION (dynamixel-sdk 4.1.0, Python): Protocol2PacketHandler.txPacket
            # calls addStuffing(txpacket) and drops its result, and addStuffing returns a new
            # list whenever stuffing makes the packet longer: such a packet goes out unstuffed,
            # LEN and CRC over the unstuffed bytes. The e-Manual's framing is `ours`.
            assert rec["sdk_tx"] == [unstuffed(ours)], rec["call"]
            assert rec["sdk_tx"] != [ours]
        else:
            assert rec["sdk_tx"] == [ours], rec["call"]


def test_sdk_add_stuffing_itself_agrees():
    """The SDK's own addStuffing (used for its return value) stuffs as uvms_twin.dxl does."""
    ph = PacketHandler(2.0)
    ours = dxl.write(1, 224, bytes.fromhex("fffffd00"))
    pkt = list(unstuffed(ours)) + [0] * 8
    stuffed = ph.addStuffing(pkt)
    crc = ph.updateCRC(0, stuffed, len(ours) - 2)
    assert bytes(stuffed[:len(ours) - 2]) + bytes((crc & 0xFF, crc >> 8)) == ours


def test_status_packets_decode_and_reencode(exchange):
    for rec in exchange["records"]:
        replies = decode_replies(rec)
        if rec["expect_instruction"][7] == dxl.SYNC_WRITE:
            assert replies == [], rec["call"]
            continue
        assert replies, rec["call"]
        for kind, p in replies:
            if kind == "fast":
                blocks = dxl.parse_fast_sync_reply(p, rec["fast"])
                assert [b.id for b in blocks] == list(IDS) and all(b.crc_ok for b in blocks)
                rebuilt = dxl.fast_sync_reply(rec["fast"], [(b.id, b.error, b.data)
                                                            for b in blocks])
                assert rebuilt == p
                assert dxl.split_packets(p)[0].crc_ok
            else:
                assert p.crc_ok and p.is_status, rec["call"]
                assert dxl.status(p.id, p.error, p.data) == p.raw, rec["call"]


def test_sdk_results_agree_with_our_decoder(exchange):
    recs = {r["call"]: r for r in exchange["records"]}
    for i in IDS:
        model, result, error = recs[f"ping({i})"]["result"]
        (p,) = dxl.split_packets(recs[f"ping({i})"]["sdk_rx"])
        assert (result, error, model) == (COMM_SUCCESS, 0, 1020)
        assert p.id == i and p.data == dxl.u16(1020) + bytes((46,))
    value, result, error = recs["read4ByteTxRx(1, 224) stuffed"]["result"]
    (p,) = dxl.split_packets(recs["read4ByteTxRx(1, 224) stuffed"]["sdk_rx"])
    assert value == 0x00FDFFFF and p.data == bytes.fromhex("fffffd00")
    assert bytes.fromhex("fffffdfd00") in p.raw  # stuffed on the wire
    # the e-Manual's (stuffed) write, sent raw, was taken as the same 4 data bytes
    rec = recs["stuffed write of Indirect Data 5..8 (raw), rxPacket"]
    assert bytes.fromhex("fffffdfd00") in rec["sdk_tx"][0]
    assert rec["result"] == (0, COMM_SUCCESS)  # error byte 0
    value, result, error = recs["read4ByteTxRx(1, 228) stuffed"]["result"]
    assert (value, result, error) == (0x00FDFFFF, COMM_SUCCESS, 0)
    assert recs["write4ByteTxRx(1, 132, 0) read-only: Access Error"]["result"] == \
        (COMM_SUCCESS, dxl.ERR_ACCESS)
    rec = recs["readTxRx(2, 660, 4) past the table: Access Error"]
    data, result, error = rec["result"]
    (p,) = dxl.split_packets(rec["sdk_rx"])
    # (the SDK slices `length` bytes after the error byte whatever the packet holds, so for a
    # reply without data it returns the CRC bytes as data)
    assert (data, result, error) == (list(p.raw[9:11]), COMM_SUCCESS, dxl.ERR_ACCESS)
    assert (p.error, p.data) == (dxl.ERR_ACCESS, b"")
    assert recs["read2ByteTxRx(1, 84)"]["result"] == (900, COMM_SUCCESS, 0)
    assert recs["read1ByteTxRx(1, 64)"]["result"] == (1, COMM_SUCCESS, 0)
    assert recs["read1ByteTxRx(3, 64) torque after reboot"]["result"] == (0, COMM_SUCCESS, 0)
    pings, result = recs["broadcastPing()"]["result"]
    assert result == COMM_SUCCESS and pings == {i: [1020, 46] for i in IDS}
    assert exchange["sync_read_result"] == COMM_SUCCESS
    sr = recs["GroupSyncRead(132, 4).txRxPacket()"]
    for i, p in zip(IDS, dxl.split_packets(sr["sdk_rx"])):
        assert p.id == i and dxl.from_le(p.data) == exchange["sync_read"][i]
    fast = dxl.parse_fast_sync_reply(recs["GroupSyncRead(126, 10).fastSyncRead()"]["sdk_rx"], 10)
    for b in fast:
        pos, vel, cur = exchange["fast_read"][b.id]
        assert dxl.from_le(b.data[6:10]) == pos and dxl.from_le(b.data[2:6]) == vel
        assert dxl.from_le(b.data[0:2]) == cur  # (the raw register: tau_i over the torque constant)
    assert exchange["bulk"][3] == 0  # Hardware Error Status


def test_twin_log_equals_sdk_bytes(exchange):
    servo = [e for e in exchange["log"] if e["port"] == "servo"]
    twin_rx = b"".join(bytes.fromhex(e["hex"]) for e in servo if e["dir"] == "rx")
    twin_tx = b"".join(bytes.fromhex(e["hex"]) for e in servo if e["dir"] in ("tx", "tx_partial"))
    sdk_tx = b"".join(b"".join(r["sdk_tx"]) for r in exchange["records"])
    sdk_rx = b"".join(r["sdk_rx"] for r in exchange["records"])
    assert twin_rx == sdk_tx
    assert twin_tx == sdk_rx
    assert not [e for e in servo if e["dir"] == "drop"]


def test_plant_moved_by_sync_write(exchange):
    st, start, goal = exchange["status"], exchange["start"], exchange["goal"]
    # lock-step: one plant step per Sync Write of Goal Position, none for the plain Write
    assert st["k"] == SYNC_WRITES and exchange["t_before"] == 0.0
    m = JointMap(2048, 1)
    for s in st["servos"]:
        i = s["id"]
        q = st["outputs"][f"q_{s['joint']}"]
        assert st["commands"][s["joint"] - 1] == pytest.approx(m.to_rad(goal[i]))
        # Present Position is the plant's joint angle in ticks; it moved toward the goal
        assert exchange["sync_read"][i] == m.to_ticks(q) == s["present_position"]
        assert abs(goal[i] - exchange["sync_read"][i]) < abs(goal[i] - start[i]) - 5


def fmu_sha256() -> str:
    return hashlib.sha256(PLANT_FMU.read_bytes()).hexdigest()


def golden_document(exchange) -> dict:
    entries = []
    for rec in exchange["records"]:
        if rec["expect_instruction"][7] == dxl.SYNC_WRITE and not rec.get("golden"):
            continue  # the same Sync Write 50 times: keep the first
        (inst,) = dxl.split_packets(rec["sdk_tx"][0])
        e = {"call": rec["call"], "instruction": rec["sdk_tx"][0].hex(),
             "instruction_decoded": {"id": inst.id, "instruction": inst.instruction,
                                     "params": inst.params.hex()}}
        if rec["sdk_tx"][0] != rec["expect_instruction"]:
            e["instruction_emanual"] = rec["expect_instruction"].hex()
            e["note"] = ("dynamixel-sdk sends this packet unstuffed (txPacket drops the result "
                         "of addStuffing); instruction_emanual is the e-Manual's framing, "
                         "which the twin also accepts")
        if rec.get("fast"):
            blocks = dxl.parse_fast_sync_reply(rec["sdk_rx"], rec["fast"])
            e["status"] = [rec["sdk_rx"].hex()]
            e["fast_sync_read"] = {"data_length": rec["fast"],
                                   "blocks": [{"id": b.id, "error": b.error,
                                               "data": b.data.hex()} for b in blocks]}
        else:
            pkts = dxl.split_packets(rec["sdk_rx"])
            e["status"] = [p.raw.hex() for p in pkts]
            e["status_decoded"] = [{"id": p.id, "error": p.error, "data": p.data.hex()}
                                   for p in pkts]
        entries.append(e)
    return {
        "about": "Every packet of a dynamixel-sdk session with the uvms_twin servos "
                 "(hil/twin/tests/test_sdk_exchange.py): instruction bytes as the official "
                 "ROBOTIS SDK built them, status bytes as the twin sent them, each with its "
                 "decoded fields (params / data destuffed, hex). Present values depend on the "
                 "plant FMU (plant_fmu_sha256); instructions do not.",
        "sdk": {"package": "dynamixel-sdk", "version": sdk_version(), "protocol": 2.0},
        "twin": {"mode": "lockstep", "step": 0.001, "ids": list(IDS),
                 "zero_ticks": 2048, "direction": 1, "return_delay_time": 250,
                 "sync_writes": SYNC_WRITES},
        "plant_fmu_sha256": fmu_sha256(),
        "exchanges": entries,
    }


def test_golden_exchange(exchange):
    doc = golden_document(exchange)
    if os.environ.get("UVMS_TWIN_UPDATE_GOLDEN") or not GOLDEN.exists():
        GOLDEN.parent.mkdir(parents=True, exist_ok=True)
        GOLDEN.write_text(json.dumps(doc, indent=1) + "\n")
    stored = json.loads(GOLDEN.read_text())
    assert [e["call"] for e in stored["exchanges"]] == [e["call"] for e in doc["exchanges"]]
    for old, new in zip(stored["exchanges"], doc["exchanges"]):
        # the SDK's instruction bytes do not depend on the plant (the Sync Writes carry goals
        # computed from the present positions, which do)
        if "GroupSyncWrite" not in old["call"] and "goal" not in old["call"]:
            assert old["instruction"] == new["instruction"], old["call"]
        # the stored file is self-consistent: every packet decodes to its recorded fields
        (inst,) = dxl.split_packets(bytes.fromhex(old["instruction"]))
        assert inst.crc_ok and {"id": inst.id, "instruction": inst.instruction,
                                "params": inst.params.hex()} == old["instruction_decoded"]
        if "status_decoded" in old:
            pkts = [dxl.split_packets(bytes.fromhex(s))[0] for s in old["status"]]
            assert all(p.crc_ok for p in pkts)
            assert [{"id": p.id, "error": p.error, "data": p.data.hex()} for p in pkts] == \
                old["status_decoded"]
    if stored["plant_fmu_sha256"] == doc["plant_fmu_sha256"]:
        assert stored == doc  # same FMU, lock-step: the same bytes, every one
