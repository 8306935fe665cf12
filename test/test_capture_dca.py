"""DCA1000EVM capture core (issue 30 items 2 and 5): protocol bytes, the device byte layout,
the frame assembler's loss/reorder/stamp rules, and the fake DCA1000 over loopback UDP.

The stream tests run a bag's frames through the fake's packetizer (1456-byte payloads) and the
assembler; :data:`CFG`'s frame is 8192 bytes, 5.63 packets, so a frame starts on a packet
boundary only every 91 frames (as a 1 MiB frame does) and most packets straddle two frames.
"""

from __future__ import annotations

import numpy as np
import pytest

from radar_repr_ros.bag.reader import RadarBagReader
from radar_repr_ros.bag.writer import RadarBagWriter
from radar_repr_ros.capture import dca1000
from radar_repr_ros.capture.assembler import FrameAssembler, first_packet_delay_s
from radar_repr_ros.capture.dca1000 import MAX_PAYLOAD_BYTES, Command
from radar_repr_ros.capture.fake import (
    FakeDCAConfig,
    Impairments,
    arrival_times,
    byte_count,
    impair,
    packetize,
    send_datagrams,
)
from radar_repr_ros.capture.layout import (
    DEVICES,
    device_bytes_from_frame,
    frame_bytes,
    frame_from_device_bytes,
)
from radar_repr_ros.capture.udp import DCA1000Client, DCA1000Receiver, DCAError, DCATimeout
from radar_repr_ros.config.radar_config import RadarConfig

CFG = RadarConfig(num_chirps=8, num_samples=32)  # 8 x 8 x 32 I/Q int16 = 8192 bytes
F = frame_bytes(CFG)
N_FRAMES = 95
TINY = RadarConfig(num_chirps=2, num_tx=2, num_rx=4, num_samples=4)  # 256-byte frames


def dense_frames(config: RadarConfig, n: int, seed: int = 0) -> list[np.ndarray]:
    """``n`` int16 I/Q frames of random full-range values (every byte matters)."""
    rng = np.random.default_rng(seed)
    shape = config.cube_shape + (2,)
    return [rng.integers(-32768, 32768, size=shape, dtype=np.int16) for _ in range(n)]


@pytest.fixture(scope="module")
def bag_frames(tmp_path_factory):
    """The frames of a bag of :data:`N_FRAMES` dense frames, as the bag reader returns them."""
    path = tmp_path_factory.mktemp("capture") / "bag"
    with RadarBagWriter(path, CFG, {"name": "capture", "seed": 0}) as w:
        for k, iq in enumerate(dense_frames(CFG, N_FRAMES)):
            w.write_frame(1_000_000_000 + k * 200_000_000, iq)
    with RadarBagReader(path) as r:
        return [np.array(iq) for _, iq in r.iter_frames(complex_=False)]


def stream(frames, device="xwr14xx", config=CFG):
    """Clean datagrams carrying ``frames`` in the device layout."""
    return list(packetize(device_bytes_from_frame(iq, config, device) for iq in frames))


def assemble(arrivals, config=CFG, device="xwr14xx", times=None, **kw):
    """Feed ``(index, datagram)`` arrivals; returns (assembler, {k: int16 frame}, [frames])."""
    asm = FrameAssembler(config, **kw)
    if times is None:
        times = np.arange(len(arrivals)) * 1e-4
    out = []
    for t, (_, d) in zip(times, arrivals, strict=True):
        out += asm.feed(float(t), d)
        assert len(asm.open_frames) <= asm.window  # bounded memory
    asm.flush()
    frames = {f.index: frame_from_device_bytes(f.data, config, device) for f in out}
    assert [f.index for f in out] == sorted(frames)  # increasing k, never twice
    return asm, frames, out


def clean(datagrams):
    return list(enumerate(datagrams))


def packets_touching(datagrams, k, size=F):
    """Indices of the datagrams that carry bytes of frame ``k``."""
    return [
        i
        for i, d in enumerate(datagrams)
        if byte_count(d) < (k + 1) * size and byte_count(d) + len(d) - 10 > k * size
    ]


# --- protocol ---------------------------------------------------------------------------------


def test_config_request_bytes_match_the_ti_tools():
    """The bytes TI's tools send (as reproduced by OpenRadar and xwr_raw_ros)."""
    assert dca1000.encode_request(Command.SYSTEM_CONNECT) == bytes.fromhex("5aa509000000aaee")
    assert dca1000.encode_request(Command.READ_FPGA_VERSION) == bytes.fromhex("5aa50e000000aaee")
    assert dca1000.encode_request(Command.RECORD_START) == bytes.fromhex("5aa505000000aaee")
    assert dca1000.encode_request(Command.RECORD_STOP) == bytes.fromhex("5aa506000000aaee")
    fpga4 = dca1000.encode_request(Command.CONFIG_FPGA_GEN, dca1000.config_fpga_payload(4))
    assert fpga4 == bytes.fromhex("5aa50300060001010102031eaaee")
    fpga2 = dca1000.encode_request(Command.CONFIG_FPGA_GEN, dca1000.config_fpga_payload(2))
    assert fpga2 == bytes.fromhex("5aa50300060001020102031eaaee")
    packet = dca1000.encode_request(Command.CONFIG_PACKET_DATA, dca1000.config_packet_payload())
    assert packet == bytes.fromhex("5aa50b000600c005350c0000aaee")  # 1472 B, 3125 x 8 ns
    assert dca1000.decode_request(fpga4) == (
        Command.CONFIG_FPGA_GEN,
        bytes.fromhex("01010102031e"),
    )
    for bad in (b"\x5a\xa5\x09\x00", fpga4[:-1], b"\x00" + fpga4[1:], fpga4[:-2] + b"\x00\x00"):
        with pytest.raises(dca1000.ProtocolError):
            dca1000.decode_request(bad)
    with pytest.raises(ValueError, match="2 or 4"):
        dca1000.config_fpga_payload(3)
    with pytest.raises(ValueError, match="5 to 500"):
        dca1000.config_packet_payload(delay_us=2.0)


def test_replies_and_data_packets_decode():
    reply = dca1000.decode_reply(bytes.fromhex("5aa50b000000aaee"))
    assert reply.command == Command.CONFIG_PACKET_DATA and reply.ok
    assert not dca1000.decode_reply(dca1000.encode_reply(Command.RECORD_START, 1)).ok
    assert dca1000.fpga_version((8 << 7) | 2) == (2, 8, False)
    assert dca1000.fpga_version(0x4000 | (1 << 7) | 3) == (3, 1, True)
    with pytest.raises(dca1000.ProtocolError):
        dca1000.decode_reply(bytes.fromhex("5aa50b000000aaef"))
    d = dca1000.encode_data_packet(7, 2**40 + 3, b"\x01\x02")
    assert d == bytes.fromhex("070000000300000000010102")  # u32 seq, u48 byte count
    p = dca1000.decode_data_packet(d)
    assert (p.sequence, p.byte_count, bytes(p.payload)) == (7, 2**40 + 3, b"\x01\x02")


# --- layout -------------------------------------------------------------------------------------


def tiny_cube():
    """int16 I/Q (2, 8, 4, 2) whose value names its place: ``1000 c + 100 v + 10 s + q``."""
    c, v, s, q = np.meshgrid(*(np.arange(n) for n in (2, 8, 4, 2)), indexing="ij")
    return (1000 * c + 100 * v + 10 * s + q).astype(np.int16)


def test_xwr14xx_layout_hand_derived():
    """SWRA581, 4 lanes: per chirp (loop m, then TX) and sample, I of RX0..3 then Q of RX0..3."""
    dev = device_bytes_from_frame(tiny_cube(), TINY, "xwr14xx").view("<i2")
    assert dev.size == 2 * 8 * 4 * 2
    # chirp loop 0, TX0 (v = rx): sample 0: I rx0..3, Q rx0..3; sample 1; ...
    assert dev[:32].tolist() == [
        0, 100, 200, 300, 1, 101, 201, 301,
        10, 110, 210, 310, 11, 111, 211, 311,
        20, 120, 220, 320, 21, 121, 221, 321,
        30, 130, 230, 330, 31, 131, 231, 331,
    ]  # fmt: skip
    # chirp loop 0, TX1 (v = 4 + rx), then chirp loop 1, TX0
    assert dev[32:40].tolist() == [400, 500, 600, 700, 401, 501, 601, 701]
    assert dev[64:72].tolist() == [1000, 1100, 1200, 1300, 1001, 1101, 1201, 1301]
    assert dev[-1] == 1000 + 700 + 30 + 1  # last: loop 1, TX1 RX3, sample 3, Q
    back = frame_from_device_bytes(dev.view(np.uint8), TINY, "xwr14xx")
    np.testing.assert_array_equal(back, tiny_cube())


@pytest.mark.parametrize("device", ["xwr16xx", "xwr18xx"])
def test_xwr16xx_layout_hand_derived(device):
    """SWRA581, 2 lanes: per chirp, RX after RX, samples in pairs I(s) I(s+1) Q(s) Q(s+1)."""
    dev = device_bytes_from_frame(tiny_cube(), TINY, device).view("<i2")
    assert dev[:32].tolist() == [
        0, 10, 1, 11, 20, 30, 21, 31,  # RX0
        100, 110, 101, 111, 120, 130, 121, 131,  # RX1
        200, 210, 201, 211, 220, 230, 221, 231,  # RX2
        300, 310, 301, 311, 320, 330, 321, 331,  # RX3
    ]  # fmt: skip
    assert dev[32:40].tolist() == [400, 410, 401, 411, 420, 430, 421, 431]  # TX1 RX0
    assert dev[64:68].tolist() == [1000, 1010, 1001, 1011]  # chirp loop 1, TX0 RX0
    back = frame_from_device_bytes(dev.view(np.uint8), TINY, device)
    np.testing.assert_array_equal(back, tiny_cube())


def test_layout_refuses_wrong_input():
    with pytest.raises(ValueError, match="device must be one of"):
        device_bytes_from_frame(tiny_cube(), TINY, "xwr68xx")
    with pytest.raises(ValueError, match="256 bytes, got 255"):
        frame_from_device_bytes(bytes(255), TINY, "xwr14xx")
    with pytest.raises(ValueError, match="int16 I/Q of shape"):
        device_bytes_from_frame(tiny_cube().astype(np.int32), TINY, "xwr14xx")
    odd = RadarConfig(num_chirps=2, num_samples=5)
    with pytest.raises(ValueError, match="num_samples must be even"):
        frame_from_device_bytes(bytes(frame_bytes(odd)), odd, "xwr18xx")


# --- assembler ----------------------------------------------------------------------------------


def test_91_frames_cycle_the_packet_phase():
    """F = 8192 = 16 * 512 and 1456 = 16 * 91: frame k starts at packet offset k F mod 1456,
    91 distinct phases, on a packet boundary only at k = 0, 91, 182, ..."""
    phases = [(k * F) % MAX_PAYLOAD_BYTES for k in range(N_FRAMES)]
    assert len(set(phases[:91])) == 91
    assert [k for k, p in enumerate(phases) if p == 0] == [0, 91]


@pytest.mark.parametrize("device", DEVICES)
def test_bag_to_bytes_to_assembler_is_bit_exact(bag_frames, device):
    datagrams = stream(bag_frames, device)
    assert len(datagrams) == -(-N_FRAMES * F // MAX_PAYLOAD_BYTES)
    asm, frames, _ = assemble(clean(datagrams), device=device)
    assert sorted(frames) == list(range(N_FRAMES))
    for k, iq in enumerate(bag_frames):
        np.testing.assert_array_equal(frames[k], iq, err_msg=f"frame {k}")
    c = asm.counters
    assert (c.frames, c.incomplete_frames, c.lost_bytes, c.duplicate_packets) == (
        N_FRAMES,
        0,
        0,
        0,
    )
    assert (c.late_packets, c.partial_first_frames, c.bad_packets) == (0, 0, 0)


def test_one_dropped_packet_costs_exactly_one_frame(bag_frames):
    datagrams = stream(bag_frames)
    drop = next(  # a packet wholly inside frame 40
        i for i, d in enumerate(datagrams) if 40 * F <= byte_count(d) <= 41 * F - len(d) + 10
    )
    asm, frames, _ = assemble(impair(datagrams, Impairments(drop={drop})))
    assert sorted(frames) == [k for k in range(N_FRAMES) if k != 40]
    for k in frames:
        np.testing.assert_array_equal(frames[k], bag_frames[k])
    assert (asm.counters.incomplete_frames, asm.counters.lost_bytes) == (1, MAX_PAYLOAD_BYTES)
    # a packet that straddles frames 50 | 51 holds bytes of both: it costs exactly those two
    straddle = packets_touching(datagrams, 51)[0]
    assert byte_count(datagrams[straddle]) < 51 * F
    asm, frames, _ = assemble(impair(datagrams, Impairments(drop={straddle})))
    assert sorted(frames) == [k for k in range(N_FRAMES) if k not in (50, 51)]
    assert (asm.counters.incomplete_frames, asm.counters.lost_bytes) == (2, MAX_PAYLOAD_BYTES)


def test_multi_frame_gap_advances_k_and_stamps_stay_on_the_grid(bag_frames):
    """No packet of frames 20..24 arrives (the packets straddling into 19 and 25 are lost with
    them); arrivals jitter by up to 2 ms and the radar's clock runs 50 ppm fast."""
    datagrams = stream(bag_frames)
    arrivals = impair(datagrams, Impairments(gap_frames=[(20, 25)], frame_bytes=F))
    period, drift, t0 = 1.0 / CFG.frame_rate_hz, 50e-6, 1000.0
    delay = first_packet_delay_s(CFG)
    times = arrival_times(
        arrivals, F, period, t0_s=t0, delay_s=delay, jitter_s=2e-3, drift=drift, seed=3
    )
    asm, frames, out = assemble(arrivals, times=times)
    assert 20 * F % MAX_PAYLOAD_BYTES and 25 * F % MAX_PAYLOAD_BYTES  # both edges mid-packet
    assert sorted(frames) == [k for k in range(N_FRAMES) if not 19 <= k <= 25]
    assert asm.counters.incomplete_frames == 7
    for k in frames:
        np.testing.assert_array_equal(frames[k], bag_frames[k])
    k = np.array([f.index for f in out])
    truth = t0 + k * period * (1 + drift)
    err = np.array([f.stamp_s for f in out]) - truth
    naive = np.array([f.first_arrival_s - delay for f in out]) - truth
    # the arrivals jitter over the full 2 ms; the stamps' typical error is 5-10x smaller
    assert np.median(np.abs(naive)) > 0.7e-3 and np.median(np.abs(err)) < 0.2e-3
    settled = k >= 30
    assert np.abs(err[settled]).max() < 0.7e-3
    # on a grid: consecutive stamps one fitted period apart (the line moves only when a new
    # lowest arrival enters the fit); the raw arrivals never are
    step_err = np.diff(err) / np.diff(k)
    assert np.mean(np.abs(step_err[settled[1:]]) < 10e-6) > 0.75
    assert np.mean(np.abs(np.diff(naive)) < 10e-6) < 0.05
    assert asm.clock.period_s == pytest.approx(period * (1 + drift), rel=1e-4)


def test_stamps_strictly_increase_under_bursty_arrivals():
    """A sender 30 ms behind on a 20 ms period for 12 frames, then in bursts 10-30 ms behind,
    then on time: each catch-up puts a new lowest arrival far under the fitted line, which
    drops by more than a period at once.  The stamps stay strictly increasing, at least half a
    period apart (before the floor: one step of -6.0 ms)."""
    fast = RadarConfig(num_chirps=8, num_samples=32, frame_rate_hz=50.0)
    period, t0, n = 0.02, 1000.0, 60
    datagrams = stream(dense_frames(fast, n, seed=4), config=fast)
    arrivals = clean(datagrams)
    times = arrival_times(arrivals, F, period, t0_s=t0)
    lag = np.zeros(n)
    lag[:12] = 0.030
    lag[12:30] = np.resize([0.0, 0.010, 0.030, 0.025, 0.012, 0.0], 18)
    frame_of = np.array([byte_count(d) // F for _, d in arrivals])
    times = np.maximum.accumulate(times + lag[frame_of])  # a FIFO link: never overtakes
    asm, frames, out = assemble(arrivals, config=fast, times=times)
    assert sorted(frames) == list(range(n))
    stamps = np.array([f.stamp_s for f in out])
    steps = np.diff(stamps)
    assert steps.min() >= 0.5 * period - 1e-9, f"stamps step back: min step {steps.min()}"
    assert 0 < asm.counters.stamp_floor_hits < n // 4  # the floor binds only at catch-ups


def test_mid_stream_start_publishes_no_partial_frame(bag_frames):
    datagrams = stream(bag_frames)
    start = 3 * F + 700  # the host starts listening inside frame 3
    asm, frames, _ = assemble(impair(datagrams, Impairments(start_byte=start)))
    first_bc = min(byte_count(d) for d in datagrams if byte_count(d) >= start)
    assert first_bc // F == 3 and first_bc % F
    assert sorted(frames) == list(range(4, N_FRAMES))
    c = asm.counters
    assert (c.partial_first_frames, c.incomplete_frames, c.lost_bytes) == (1, 0, 0)
    # frame 91 starts on a packet boundary: a start there loses nothing
    asm, frames, _ = assemble(impair(datagrams, Impairments(start_byte=91 * F)))
    assert sorted(frames) == list(range(91, N_FRAMES))
    assert asm.counters.partial_first_frames == 0
    np.testing.assert_array_equal(frames[91], bag_frames[91])


def test_duplicates_and_swaps_within_the_window_are_recovered_and_counted(bag_frames):
    datagrams = stream(bag_frames)
    boundary = packets_touching(datagrams, 31)[0]  # straddles frames 30 | 31
    imp = Impairments(
        duplicate={5, 17, 60, boundary + 3}, duplicate_lag=3, swap={8, 40, boundary, 200}
    )
    arrivals = impair(datagrams, imp)
    assert [i for i, _ in arrivals] != sorted(i for i, _ in arrivals)
    asm, frames, _ = assemble(arrivals)
    assert sorted(frames) == list(range(N_FRAMES))
    for k in frames:
        np.testing.assert_array_equal(frames[k], bag_frames[k])
    c = asm.counters
    assert (c.duplicate_packets, c.incomplete_frames, c.lost_bytes, c.late_packets) == (4, 0, 0, 0)


def test_a_packet_later_than_the_window_counts_as_late(bag_frames):
    datagrams = stream(bag_frames)
    arrivals = clean(datagrams)
    victim = packets_touching(datagrams, 10)[2]  # inside frame 10
    moved = arrivals.pop(victim)
    arrivals.insert(packets_touching(datagrams, 14)[0], moved)  # arrives during frame 14
    arrivals.insert(packets_touching(datagrams, 14)[0], arrivals[victim])  # and a copy of a
    # packet of frame 10 (given up): late too; a copy of a packet of frame 90 (emitted): dup
    arrivals.append(arrivals[packets_touching(datagrams, 90)[2]])
    asm, frames, _ = assemble(arrivals, window=3)
    assert 10 not in frames and len(frames) == N_FRAMES - 1
    c = asm.counters
    assert (c.late_packets, c.incomplete_frames, c.lost_bytes) == (2, 1, MAX_PAYLOAD_BYTES)
    assert c.duplicate_packets == 1
    # arriving before the next frame completed, it is put back in place
    arrivals = clean(datagrams)
    moved = arrivals.pop(victim)
    arrivals.insert(packets_touching(datagrams, 11)[2], moved)
    asm, frames, _ = assemble(arrivals)
    assert len(frames) == N_FRAMES and asm.counters.late_packets == 0
    np.testing.assert_array_equal(frames[10], bag_frames[10])


def test_tiny_frames_several_per_packet():
    """F = 256 < 1456: a packet spans 6-7 frames; a lost packet costs exactly those."""
    tiny = dense_frames(TINY, 60, seed=4)
    datagrams = stream(tiny, config=TINY)
    asm, frames, _ = assemble(clean(datagrams), config=TINY, window=8)
    assert sorted(frames) == list(range(60))
    for k in frames:
        np.testing.assert_array_equal(frames[k], tiny[k])
    size = frame_bytes(TINY)
    bc = byte_count(datagrams[3])
    touched = set(range(bc // size, (bc + MAX_PAYLOAD_BYTES - 1) // size + 1))
    asm, frames, _ = assemble(impair(datagrams, Impairments(drop={3})), config=TINY, window=8)
    assert sorted(frames) == sorted(set(range(60)) - touched)
    assert asm.counters.incomplete_frames == len(touched) == 6
    assert asm.counters.lost_bytes == MAX_PAYLOAD_BYTES


def test_bad_packets_are_dropped_and_counted(bag_frames):
    datagrams = stream(bag_frames[:4])
    overlapping = dca1000.encode_data_packet(99, byte_count(datagrams[2]) + 2, bytes(100))
    short = b"\x01\x00\x00\x00\x00\x00"
    arrivals = clean([datagrams[0], short, *datagrams[1:3], overlapping, *datagrams[3:]])
    asm, frames, _ = assemble(arrivals)
    assert sorted(frames) == [0, 1, 2, 3]
    assert asm.counters.bad_packets == 2
    for k in frames:
        np.testing.assert_array_equal(frames[k], bag_frames[k])


def test_assembler_refuses_bad_arguments():
    with pytest.raises(ValueError, match="RadarConfig or frame_bytes"):
        FrameAssembler()
    with pytest.raises(ValueError, match="window"):
        FrameAssembler(CFG, window=0)


# --- the fake DCA1000 over loopback UDP --------------------------------------------------------


def test_config_client_against_the_fake_dca():
    with FakeDCAConfig() as fake:
        with DCA1000Client("127.0.0.1", fake.address[0], 0, dca_config_port=fake.address[1],
                           timeout_s=0.5) as client:  # fmt: skip
            assert client.setup(lanes=4) == (2, 8, False)
            client.start_record()
            client.stop_record()
        assert [c for c, _ in fake.commands] == [
            Command.SYSTEM_CONNECT,
            Command.READ_FPGA_VERSION,
            Command.CONFIG_FPGA_GEN,
            Command.CONFIG_PACKET_DATA,
            Command.RECORD_START,
            Command.RECORD_STOP,
        ]
        assert fake.commands[2][1] == dca1000.config_fpga_payload(4)
    with FakeDCAConfig(status={Command.CONFIG_FPGA_GEN: 1}) as fake:
        with DCA1000Client("127.0.0.1", fake.address[0], 0, dca_config_port=fake.address[1],
                           timeout_s=0.5) as client:  # fmt: skip
            with pytest.raises(DCAError, match=r"refused CONFIG_FPGA_GEN \(status 1\)"):
                client.setup(lanes=2)
    with FakeDCAConfig(silent={Command.RECORD_START}) as fake:
        with DCA1000Client("127.0.0.1", fake.address[0], 0, dca_config_port=fake.address[1],
                           timeout_s=0.2) as client:  # fmt: skip
            client.setup(lanes=4)
            with pytest.raises(DCATimeout, match="did not answer RECORD_START within 0.2 s"):
                client.start_record()
            assert client.timeouts == 1


def test_loopback_udp_stream_is_bit_exact(bag_frames):
    """The fake streams the bag from 127.0.0.2 to a receiver on 127.0.0.1, in bursts below the
    default socket buffer, with one lost packet and one swap."""
    datagrams = stream(bag_frames)
    lost = packets_touching(datagrams, 30)[2]
    arrivals = [d for _, d in impair(datagrams, Impairments(drop={lost}, swap={100}))]
    with DCA1000Receiver(FrameAssembler(CFG), "127.0.0.1", 0, socket_buffer=1 << 20) as rx:
        assert rx.socket_buffer >= 100_000
        out = []
        for i in range(0, len(arrivals), 50):  # 50 x 1466 B per burst
            send_datagrams(arrivals[i : i + 50], rx.address)
            out += rx.poll(timeout_s=1.0)
        c = rx.assembler.counters
    assert c.packets == len(arrivals)
    assert [f.index for f in out] == [k for k in range(N_FRAMES) if k != 30]
    for f in out:
        np.testing.assert_array_equal(frame_from_device_bytes(f.data, CFG, "xwr14xx"),
                                      bag_frames[f.index])  # fmt: skip
    assert (c.incomplete_frames, c.lost_bytes) == (1, MAX_PAYLOAD_BYTES)
