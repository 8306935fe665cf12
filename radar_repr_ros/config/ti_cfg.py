"""TI mmWave SDK CLI configuration files (``.cfg``) <-> :class:`RadarConfig`.

Pure Python (no rclpy, no numpy arithmetic of its own).  A ``.cfg`` is the list of CLI commands
the radar's firmware takes over its CLI UART, one a line, ``%`` starting a comment::

    channelCfg 15 5 0                                   rxChannelEn txChannelEn cascading
    adcCfg 2 1                                          16-bit, complex 1x
    profileCfg 0 77 40 11 68 0 0 50 1 256 6240 0 0 30   GHz us us us - - MHz/us us - ksps ...
    chirpCfg 0 0 0 0 0 0 0 1                            chirp 0 on TX0
    chirpCfg 1 1 0 0 0 0 0 4                            chirp 1 on TX2
    frameCfg 0 1 128 0 200 1 0                          chirps 0..1, 128 loops, 200 ms

:func:`parse_ti_cfg` reads and checks one (:class:`TiCfg`), :func:`radar_config_from_ti_cfg`
gives its :class:`RadarConfig`, :func:`ti_cfg_from_radar_config` writes one.  Units are converted
with decimal arithmetic (``Decimal(token).scaleb(n)``), so ``77`` GHz is exactly ``77e9`` Hz
and ``40`` us exactly ``40e-6`` s: the paper's Table I file gives ``RadarConfig()`` field for
field, and a written value reads back to the same float.

What the package cannot serve is refused with one :class:`TiCfgError` line naming the file, the
line, the command and the field: the elevation TX (3 TX on an IWR1443), real or complex-2x
sampling, a sample rate over the device's ADC/IF limit, chirps that are not one TX each in
ascending TDM order, a frame longer than its period, advanced/continuous frames, BPM, unknown
commands and malformed lines.  The commands without a :class:`RadarConfig` field (the
processing commands of TI's demo, TX back-off, RX gain, HPF2, frame count, trigger, ...) are
kept in ``extra["ti_cfg"]``: the raw command lines and the decoded values, so that an exported
config gives the same command sequence back.
"""

from __future__ import annotations

import os
import re
from dataclasses import asdict, dataclass
from decimal import Decimal, InvalidOperation
from typing import Any, NoReturn

from .radar_config import MAP_FIELDS, ConfigError, RadarConfig

__all__ = [
    "DEVICES",
    "MAX_CFG_BYTES",
    "StreamFormat",
    "TiCfg",
    "TiCfgError",
    "TiDevice",
    "parse_ti_cfg",
    "radar_config_from_ti_cfg",
    "read_ti_cfg",
    "ti_cfg_from_radar_config",
]

#: a .cfg larger than this is refused before it is read (TI's demo files are about 1.5 KB)
MAX_CFG_BYTES = 1 << 20


class TiCfgError(ConfigError):
    """A ``.cfg`` that is malformed or that the package cannot serve (one line)."""


@dataclass(frozen=True)
class TiDevice:
    """What the package needs to know of one radar family.

    ``azimuth_tx``: the TX (mask bit numbers) that form the uniform azimuth array with the 4 RX
    at lambda/2 (TX spacing 2 lambda), in TDM order; ``elevation_tx``: the ones offset in
    elevation, which the package's 1-D array cannot place.  ``max_sample_rate_ksps``: the
    complex-1x ADC rate limit (the IF bandwidth is 80 % of it).  ``lvds_lanes``: the LVDS
    lanes the DCA1000EVM must be set for.  ``firmware``: the CLI the exported file is written
    for (``lvds_stream``: the SDK's xwr14xx LVDS streaming firmware, ``testFmkCfg`` +
    ``setProfileCfg``; ``mmw_demo``: the SDK 3.x out-of-box demo, ``adcbufCfg`` +
    ``lvdsStreamCfg``)."""

    name: str
    num_tx: int
    azimuth_tx: tuple[int, ...]
    elevation_tx: tuple[int, ...]
    num_rx: int
    max_sample_rate_ksps: int
    if_bandwidth_hz: float
    band_hz: tuple[float, float]
    max_slope_mhz_per_us: float
    lvds_lanes: int
    firmware: str
    low_power_adc: int  # lowPower <adcMode> the exported file sets


#: The radar families (data-sheet figures: IF bandwidth 15 / 5 / 10 MHz, complex ADC rate
#: 18.75 / 6.25 / 12.5 Msps, 76-81 GHz, slope up to 100 MHz/us; xWR14xx streams over 4 LVDS
#: lanes, xWR16xx/18xx over 2, SWRA581).
DEVICES: dict[str, TiDevice] = {
    "xwr14xx": TiDevice(
        "xwr14xx", 3, (0, 2), (1,), 4, 18750, 15e6, (76e9, 81e9), 100.0, 4, "lvds_stream", 1
    ),
    "xwr16xx": TiDevice(
        "xwr16xx", 2, (0, 1), (), 4, 6250, 5e6, (76e9, 81e9), 100.0, 2, "mmw_demo", 0
    ),
    "xwr18xx": TiDevice(
        "xwr18xx", 3, (0, 2), (1,), 4, 12500, 10e6, (76e9, 81e9), 100.0, 2, "mmw_demo", 0
    ),
}

#: profileCfg hpfCornerFreq1 code -> IF high-pass corner, Hz (RadarConfig.if_highpass_hz)
HPF1_HZ = {0: 175e3, 1: 235e3, 2: 350e3, 3: 700e3}

# The argument lists of the commands this module reads: (name, kind) with kind "int" (decimal
# integer), "num" (decimal number) or "word".  A leading "subFrameIdx?" may be left out (the
# SDK 1.x/2.x xwr14xx syntax).
_INT, _NUM, _WORD = "int", "num", "word"
_SPECS: dict[str, tuple[tuple[str, str], ...]] = {
    "sensorStart": (("doReconfig?", _INT),),
    "sensorStop": (),
    "flushCfg": (),
    "dfeDataOutputMode": (("modeType", _INT),),
    "channelCfg": (("rxChannelEn", _INT), ("txChannelEn", _INT), ("cascading", _INT)),
    "adcCfg": (("numADCBits", _INT), ("adcOutputFmt", _INT)),
    "adcbufCfg": (
        ("subFrameIdx?", _INT),
        ("adcOutputFmt", _INT),
        ("SampleSwap", _INT),
        ("ChanInterleave", _INT),
        ("ChirpThreshold", _INT),
    ),
    "testFmkCfg": (
        ("adcOutputFmt", _INT),
        ("SampleSwap", _INT),
        ("ChanInterleave", _INT),
        ("ChirpThreshold", _INT),
    ),
    "profileCfg": (
        ("profileId", _INT),
        ("startFreq", _NUM),  # GHz
        ("idleTime", _NUM),  # us
        ("adcStartTime", _NUM),  # us
        ("rampEndTime", _NUM),  # us
        ("txOutPower", _INT),  # back-off code
        ("txPhaseShifter", _INT),
        ("freqSlopeConst", _NUM),  # MHz/us
        ("txStartTime", _NUM),  # us
        ("numAdcSamples", _INT),
        ("digOutSampleRate", _INT),  # ksps
        ("hpfCornerFreq1", _INT),
        ("hpfCornerFreq2", _INT),
        ("rxGain", _INT),  # dB (OR'ed with the RF gain target)
    ),
    "chirpCfg": (
        ("chirpStartIndex", _INT),
        ("chirpEndIndex", _INT),
        ("profileId", _INT),
        ("startFreqVar", _NUM),  # Hz
        ("freqSlopeVar", _NUM),  # kHz/us
        ("idleTimeVar", _NUM),  # us
        ("adcStartTimeVar", _NUM),  # us
        ("txEnable", _INT),  # TX mask
    ),
    "frameCfg": (
        ("chirpStartIndex", _INT),
        ("chirpEndIndex", _INT),
        ("numLoops", _INT),
        ("numFrames", _INT),
        ("framePeriodicity", _NUM),  # ms
        ("triggerSelect", _INT),
        ("frameTriggerDelay", _NUM),  # ms
    ),
    "lowPower": (("dontCare", _INT), ("adcMode", _INT)),
    "lvdsStreamCfg": (
        ("subFrameIdx", _INT),
        ("enableHeader", _INT),
        ("dataFmt", _INT),
        ("enableSW", _INT),
    ),
    "setProfileCfg": (("header", _WORD), ("dataFmt", _WORD), ("swStream", _WORD)),
    "bpmCfg": (
        ("subFrameIdx?", _INT),
        ("enabled", _INT),
        ("chirp0Idx", _INT),
        ("chirp1Idx", _INT),
    ),
}

#: commands whose frames the package cannot serve: command -> why
_REFUSED = {
    "advFrameCfg": "advanced frames (sub-frames) are not supported: use frameCfg",
    "subFrameCfg": "advanced frames (sub-frames) are not supported: use frameCfg",
    "contModeCfg": "continuous chirping is not supported: use frameCfg",
}

#: the other commands of TI's SDK firmware (out-of-box demo, lvds_stream): kept verbatim in
#: extra, never interpreted
_KEPT = frozenset(
    {
        "guiMonitor",
        "cfarCfg",
        "cfarFovCfg",
        "aoaFovCfg",
        "peakGrouping",
        "multiObjBeamForming",
        "calibDcRangeSig",
        "clutterRemoval",
        "extendedMaxVelocity",
        "compRangeBiasAndRxChanPhase",
        "measureRangeBiasAndRxChanPhase",
        "CQRxSatMonitor",
        "CQSigImgMonitor",
        "analogMonitor",
        "calibData",
        "nearFieldCfg",
        "dataLogger",
        "configDataPort",
        "queryDemoStatus",
    }
)

#: the commands the exporter renders from RadarConfig fields (the others are kept as imported)
_DERIVED = ("channelCfg", "profileCfg", "chirpCfg", "frameCfg")
#: the commands that may appear once
_SINGLE = (
    "dfeDataOutputMode",
    "channelCfg",
    "adcCfg",
    "adcbufCfg",
    "testFmkCfg",
    "profileCfg",
    "frameCfg",
    "lowPower",
    "lvdsStreamCfg",
    "setProfileCfg",
)
_REQUIRED = ("channelCfg", "adcCfg", "profileCfg", "chirpCfg", "frameCfg")

_INT_RE = re.compile(r"[+-]?\d+\Z")
_NUM_RE = re.compile(r"[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?\Z")
_NAME_RE = re.compile(r"[A-Za-z][A-Za-z0-9_]*\Z")


@dataclass(frozen=True)
class TiCommand:
    """One command line: 1-based ``line`` number, ``name``, decoded ``values`` by argument name
    (int, Decimal or str), and ``text``: the line without its comment, whitespace collapsed."""

    line: int
    name: str
    values: dict[str, Any]
    text: str


@dataclass(frozen=True)
class StreamFormat:
    """How the radar's samples leave it, as far as the ``.cfg`` says (for the DCA1000 side).

    ``lanes``: LVDS lanes of the device family (xwr14xx 4, xwr16xx/18xx 2); ``adc_bits`` 16;
    ``iq_swap`` (adcbufCfg/testFmkCfg SampleSwap: 0 I in the LSB, 1 Q in the LSB) and
    ``channel_interleave`` (ChanInterleave: 0 interleaved, 1 non-interleaved), None when the
    file sets no ADC buffer; ``lvds_enabled``: an LVDS hardware session is configured
    (lvdsStreamCfg dataFmt != 0, or setProfileCfg), None when the file does not say;
    ``lvds_header``: the HSI header is on (the DCA1000 then receives it with the samples);
    ``lvds_data_format``: "ADC", "CP_ADC_CQ", ... (None when not given); ``lvds_software``:
    the firmware's software (user-buffer) session is on."""

    device: str
    lanes: int
    adc_bits: int
    iq_swap: int | None
    channel_interleave: int | None
    lvds_enabled: bool | None
    lvds_header: bool | None
    lvds_data_format: str | None
    lvds_software: bool | None


@dataclass(frozen=True)
class TiCfg:
    """A parsed and checked ``.cfg``: its :class:`RadarConfig` (``config``, with the commands in
    ``extra["ti_cfg"]``), the TX of each chirp of a loop in TDM order (``tx_order``, mask bit
    numbers), the RX channels, the stream format, and the command lines."""

    source: str
    device: TiDevice
    config: RadarConfig
    tx_order: tuple[int, ...]
    rx_channels: tuple[int, ...]
    stream: StreamFormat
    commands: tuple[TiCommand, ...]


# --- reading ---------------------------------------------------------------------------------
def read_ti_cfg(path: str | os.PathLike, device: str = "xwr14xx") -> TiCfg:
    """The checked ``.cfg`` at ``path`` (size checked before it is read; UTF-8, or Latin-1 for a
    file whose comments hold other bytes)."""
    size = os.stat(path).st_size
    if size > MAX_CFG_BYTES:
        raise TiCfgError(f"TI cfg {path}: {size} bytes, over the {MAX_CFG_BYTES}-byte limit")
    with open(path, "rb") as fh:
        data = fh.read(MAX_CFG_BYTES + 1)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        text = data.decode("latin-1")
    return parse_ti_cfg(text, source=f"TI cfg {path}", device=device)


def radar_config_from_ti_cfg(
    text: str, source: str = "TI cfg", device: str = "xwr14xx"
) -> RadarConfig:
    """The :class:`RadarConfig` of a ``.cfg`` text (:func:`parse_ti_cfg`)."""
    return parse_ti_cfg(text, source, device).config


def parse_ti_cfg(text: str, source: str = "TI cfg", device: str = "xwr14xx") -> TiCfg:
    """Parse and check a TI mmWave SDK CLI ``.cfg`` text for ``device`` (:data:`DEVICES`).

    Units (cfg -> RadarConfig): profileCfg startFreq GHz -> start_frequency_hz (x 1e9),
    idleTime / adcStartTime / rampEndTime us -> s (/ 1e6), freqSlopeConst MHz/us -> Hz/s
    (x 1e12), digOutSampleRate ksps -> sample_rate_hz (x 1e3), numAdcSamples -> num_samples,
    hpfCornerFreq1 code -> if_highpass_hz; frameCfg numLoops -> num_chirps (chirps per TX),
    framePeriodicity ms -> frame_rate_hz = 1000 / ms; the chirps of one loop (frameCfg
    chirpStartIndex..chirpEndIndex, one TX each) -> num_tx; channelCfg rxChannelEn bits ->
    num_rx.  Raises :class:`TiCfgError` (one line: source, line, command, field)."""
    dev = _device(device)
    if not isinstance(text, str):
        raise TiCfgError(f"{source}: expected text, got {type(text).__name__}")
    commands = _tokenize(text, source)
    by_name: dict[str, list[TiCommand]] = {}
    for cmd in commands:
        by_name.setdefault(cmd.name, []).append(cmd)
    for name in _SINGLE:
        found = by_name.get(name, [])
        if len(found) > 1:
            raise TiCfgError(
                f"{source} line {found[1].line}: a second {name} (the first is on line "
                f"{found[0].line}); the package serves one {name}"
            )
    for name in _REQUIRED:
        if name not in by_name:
            raise TiCfgError(f"{source}: no {name} command; a radar config needs {name}")

    def one(name: str) -> TiCommand | None:
        return by_name[name][0] if name in by_name else None

    err = _Errors(source)
    mode = one("dfeDataOutputMode")
    if mode is not None and mode.values["modeType"] != 1:
        what = {2: "continuous chirping", 3: "advanced frames"}.get(
            mode.values["modeType"], "an unknown mode"
        )
        err.raise_(mode, "modeType", f"is {what}; the package serves frames (1)")
    bpm = [c for c in by_name.get("bpmCfg", []) if c.values["enabled"] != 0]
    if bpm:
        err.raise_(bpm[0], "enabled", "turns on BPM-MIMO; the package serves TDM-MIMO (0)")

    # --- ADC ------------------------------------------------------------------------------
    adc = by_name["adcCfg"][0]
    if adc.values["adcOutputFmt"] == 0:
        err.raise_(adc, "adcOutputFmt", "is real-only sampling; the package takes complex 1x I/Q")
    if adc.values["adcOutputFmt"] != 1:
        err.raise_(adc, "adcOutputFmt", "must be 1 (complex 1x; 2 is complex 2x, image band on)")
    if adc.values["numADCBits"] != 2:
        err.raise_(adc, "numADCBits", "must be 2 (16-bit samples; 0 is 12-bit, 1 is 14-bit)")
    buf = one("adcbufCfg") or one("testFmkCfg")
    if buf is not None:
        if buf.values["adcOutputFmt"] != 0:
            err.raise_(buf, "adcOutputFmt", "is real-only; the package takes complex (0)")
        for name in ("SampleSwap", "ChanInterleave"):
            if buf.values[name] not in (0, 1):
                err.raise_(buf, name, "must be 0 or 1")

    # --- channels and chirps ----------------------------------------------------------------
    chan = by_name["channelCfg"][0]
    rx_mask, tx_mask = chan.values["rxChannelEn"], chan.values["txChannelEn"]
    if chan.values["cascading"] != 0:
        err.raise_(chan, "cascading", "must be 0 (single chip)")
    if not 0 < tx_mask < (1 << dev.num_tx):
        err.raise_(chan, "txChannelEn", f"must enable some of the {dev.num_tx} TX of {dev.name}")
    elevation = [tx for tx in dev.elevation_tx if tx_mask >> tx & 1]
    if elevation:
        n = bin(tx_mask).count("1")
        err.raise_(
            chan,
            "txChannelEn",
            f"enables {n} TX ({_tx_names(tx_mask)}): TX{elevation[0]} is the {dev.name} "
            "elevation TX; the package's TDM azimuth array takes "
            f"{' and '.join(f'TX{t}' for t in dev.azimuth_tx)} (txChannelEn "
            f"{sum(1 << t for t in dev.azimuth_tx)})",
        )
    if not 0 < rx_mask < (1 << dev.num_rx):
        err.raise_(chan, "rxChannelEn", f"must enable some of the {dev.num_rx} RX of {dev.name}")
    rx_channels = tuple(r for r in range(dev.num_rx) if rx_mask >> r & 1)
    if rx_channels != tuple(range(rx_channels[0], rx_channels[-1] + 1)):
        err.raise_(chan, "rxChannelEn", "must enable adjacent RX (a uniform lambda/2 array)")

    prof = by_name["profileCfg"][0]
    frame = by_name["frameCfg"][0]
    fv, pv = frame.values, prof.values
    first, last = fv["chirpStartIndex"], fv["chirpEndIndex"]
    if not 0 <= first <= last <= 511:
        err.raise_(frame, "chirpEndIndex", "must satisfy 0 <= chirpStartIndex <= it <= 511")
    chirp_of: dict[int, TiCommand] = {}
    for ch in by_name["chirpCfg"]:
        a, b = ch.values["chirpStartIndex"], ch.values["chirpEndIndex"]
        if not 0 <= a <= b <= 511:
            err.raise_(ch, "chirpEndIndex", "must satisfy 0 <= chirpStartIndex <= it <= 511")
        for i in range(a, b + 1):
            if i in chirp_of:
                err.raise_(ch, "chirpStartIndex", f"redefines chirp {i} (line {chirp_of[i].line})")
            chirp_of[i] = ch
    tx_order: list[int] = []
    for i in range(first, last + 1):
        if i not in chirp_of:
            err.raise_(frame, "chirpEndIndex", f"takes chirp {i}, which no chirpCfg defines")
        ch = chirp_of[i]
        cv = ch.values
        if cv["profileId"] != pv["profileId"]:
            err.raise_(ch, "profileId", f"is not the profileCfg's {pv['profileId']}")
        for name in ("startFreqVar", "freqSlopeVar", "idleTimeVar", "adcStartTimeVar"):
            if cv[name] != 0:
                err.raise_(ch, name, "must be 0: the package assumes identical chirps")
        mask = cv["txEnable"]
        if mask <= 0 or mask & (mask - 1):
            err.raise_(ch, "txEnable", "must enable exactly one TX (TDM-MIMO)")
        tx = mask.bit_length() - 1
        if not tx_mask >> tx & 1:
            err.raise_(ch, "txEnable", f"uses TX{tx}, which channelCfg txChannelEn disables")
        if tx_order and tx <= tx_order[-1]:
            err.raise_(
                ch,
                "txEnable",
                f"puts TX{tx} after TX{tx_order[-1]}: the TDM order must be ascending "
                f"({', '.join(f'TX{t}' for t in dev.azimuth_tx)}) so that virtual antenna "
                "v = tx * num_rx + rx runs along the array",
            )
        tx_order.append(tx)
    if len(tx_order) > 1 and rx_channels != tuple(range(dev.num_rx)):
        err.raise_(
            chan,
            "rxChannelEn",
            f"with {len(tx_order)} TX the virtual array is uniform only with all {dev.num_rx} "
            f"RX (rxChannelEn {(1 << dev.num_rx) - 1})",
        )

    # --- profile -----------------------------------------------------------------------------
    start_hz = _scaled(pv["startFreq"], 9)
    slope = _scaled(pv["freqSlopeConst"], 12)
    fs_ksps = pv["digOutSampleRate"]
    idle_s = _scaled(pv["idleTime"], -6)
    adc_start_s = _scaled(pv["adcStartTime"], -6)
    ramp_end_s = _scaled(pv["rampEndTime"], -6)
    n_samples = pv["numAdcSamples"]
    low, high = dev.band_hz
    if not low <= start_hz < high:
        err.raise_(
            prof, "startFreq", f"must be in the {dev.name} band {low / 1e9:g}-{high / 1e9:g} GHz"
        )
    if not 0 < slope <= dev.max_slope_mhz_per_us * 1e12:
        err.raise_(
            prof,
            "freqSlopeConst",
            f"must be positive and at most {dev.max_slope_mhz_per_us:g} MHz/us",
        )
    if fs_ksps <= 0:
        err.raise_(prof, "digOutSampleRate", "must be positive")
    if fs_ksps > dev.max_sample_rate_ksps:
        err.raise_(
            prof,
            "digOutSampleRate",
            f"is over the {dev.name} limit of {dev.max_sample_rate_ksps} ksps (complex 1x ADC; "
            f"IF bandwidth {dev.if_bandwidth_hz / 1e6:g} MHz)",
        )
    if n_samples <= 0:
        err.raise_(prof, "numAdcSamples", "must be positive")
    for name, value in (("idleTime", idle_s), ("adcStartTime", adc_start_s)):
        if value < 0:
            err.raise_(prof, name, "must not be negative")
    sampling_end = adc_start_s + n_samples / (fs_ksps * 1e3)
    if sampling_end > ramp_end_s * (1 + 1e-12):
        err.raise_(
            prof,
            "rampEndTime",
            f"ends the ramp before the sampling does ({sampling_end * 1e6:.2f} us: "
            f"adcStartTime + {n_samples} samples at {fs_ksps} ksps)",
        )
    sweep_end = start_hz + slope * ramp_end_s
    if sweep_end > high * (1 + 1e-12):
        err.raise_(
            prof, "rampEndTime", f"ends the sweep at {_ghz(sweep_end)}, above the {dev.name} band"
        )
    if pv["hpfCornerFreq1"] not in HPF1_HZ:
        err.raise_(prof, "hpfCornerFreq1", "must be 0-3 (175, 235, 350, 700 kHz)")
    if pv["hpfCornerFreq2"] not in (0, 1, 2, 3):
        err.raise_(prof, "hpfCornerFreq2", "must be 0-3 (350 kHz, 700 kHz, 1.4 MHz, 2.8 MHz)")

    # --- frame -------------------------------------------------------------------------------
    loops = fv["numLoops"]
    if not 1 <= loops <= 255:
        err.raise_(frame, "numLoops", "must be 1-255")
    if loops % 2:
        err.raise_(frame, "numLoops", "must be even (the Doppler axis puts 0 m/s at bin C/2)")
    if not 0 <= fv["numFrames"] <= 65535:
        err.raise_(frame, "numFrames", "must be 0-65535 (0: until sensorStop)")
    if fv["framePeriodicity"] <= 0:
        err.raise_(frame, "framePeriodicity", "must be positive")
    if fv["triggerSelect"] not in (1, 2):
        err.raise_(frame, "triggerSelect", "must be 1 (software) or 2 (hardware)")
    period_s = _scaled(fv["framePeriodicity"], -3)
    active_s = loops * len(tx_order) * (idle_s + ramp_end_s)
    if active_s > period_s:
        err.raise_(
            frame,
            "framePeriodicity",
            f"is shorter than the chirps of one frame ({active_s * 1e3:.3f} ms: {loops} loops x "
            f"{len(tx_order)} chirps x (idleTime + rampEndTime))",
        )
    frame_rate = float(Decimal(1000) / fv["framePeriodicity"])
    low_power = one("lowPower")
    if low_power is not None and low_power.values["adcMode"] not in (0, 1):
        err.raise_(low_power, "adcMode", "must be 0 (regular) or 1 (low power)")

    stream = _stream_format(dev, buf, one("lvdsStreamCfg"), one("setProfileCfg"), err)
    extra = {
        "ti_cfg": {
            "device": dev.name,
            "commands": [c.text for c in commands],
            "tx_order": list(tx_order),
            "rx_channels": list(rx_channels),
            "unmapped": {
                "profileId": pv["profileId"],
                "txOutPower": pv["txOutPower"],
                "txPhaseShifter": pv["txPhaseShifter"],
                "txStartTime_us": float(pv["txStartTime"]),
                "hpfCornerFreq2": pv["hpfCornerFreq2"],
                "rxGain": pv["rxGain"],
                "numFrames": fv["numFrames"],
                "triggerSelect": fv["triggerSelect"],
                "frameTriggerDelay_ms": float(fv["frameTriggerDelay"]),
                "lowPowerAdcMode": None if low_power is None else low_power.values["adcMode"],
            },
            "stream": asdict(stream),
        }
    }
    try:
        config = RadarConfig(
            num_chirps=loops,
            num_tx=len(tx_order),
            num_rx=len(rx_channels),
            num_samples=n_samples,
            start_frequency_hz=start_hz,
            slope_hz_per_s=slope,
            sample_rate_hz=float(fs_ksps * 1000),
            adc_start_time_s=adc_start_s,
            ramp_end_time_s=ramp_end_s,
            idle_time_s=idle_s,
            frame_rate_hz=frame_rate,
            if_highpass_hz=HPF1_HZ[pv["hpfCornerFreq1"]],
            extra=extra,
        )
    except ConfigError as exc:  # e.g. a frame over the memory limit
        raise TiCfgError(f"{source}: {exc}") from None
    return TiCfg(source, dev, config, tuple(tx_order), rx_channels, stream, tuple(commands))


class _Errors:
    def __init__(self, source: str) -> None:
        self.source = source

    def raise_(self, cmd: TiCommand, field: str, why: str) -> NoReturn:
        value = cmd.values.get(field)
        shown = "" if value is None else f" {value}"
        raise TiCfgError(f"{self.source} line {cmd.line}: {cmd.name} {field}{shown} {why}")


def _tokenize(text: str, source: str) -> list[TiCommand]:
    commands = []
    for number, raw in enumerate(text.split("\n"), start=1):
        line = raw.split("%", 1)[0].strip()
        if not line:
            continue
        words = line.split()
        name, args = words[0], words[1:]
        where = f"{source} line {number}"
        if name in _REFUSED:
            raise TiCfgError(f"{where}: {name}: {_REFUSED[name]}")
        if name in _KEPT:
            commands.append(TiCommand(number, name, {}, " ".join(words)))
            continue
        spec = _SPECS.get(name)
        if spec is None:
            shown = name if _NAME_RE.match(name) and len(name) <= 40 else repr(name[:40])
            raise TiCfgError(f"{where}: unknown command {shown} (not a TI mmWave SDK CLI command)")
        if spec and spec[0][0].endswith("?") and len(args) == len(spec) - 1:
            spec = spec[1:]
        if len(args) != len(spec):
            raise TiCfgError(
                f"{where}: {name} takes {len(spec)} values ({' '.join(s for s, _ in spec)}), "
                f"got {len(args)}"
            )
        values: dict[str, Any] = {}
        for (field, kind), token in zip(spec, args, strict=True):
            field = field.rstrip("?")
            if kind == _INT:
                if not _INT_RE.match(token):
                    raise TiCfgError(f"{where}: {name} {field} must be an integer, got {token!r}")
                values[field] = int(token)
            elif kind == _NUM:
                if not _NUM_RE.match(token):
                    raise TiCfgError(f"{where}: {name} {field} must be a number, got {token!r}")
                try:
                    values[field] = Decimal(token)
                except InvalidOperation:  # pragma: no cover - the pattern admits only numbers
                    raise TiCfgError(f"{where}: {name} {field}: bad number {token!r}") from None
            else:
                values[field] = token
        commands.append(TiCommand(number, name, values, " ".join(words)))
    return commands


def _stream_format(
    dev: TiDevice,
    buf: TiCommand | None,
    lvds: TiCommand | None,
    setprof: TiCommand | None,
    err: _Errors,
) -> StreamFormat:
    enabled = header = software = None
    fmt: str | None = None
    if lvds is not None:
        codes = {0: None, 1: "ADC", 4: "CP_ADC_CQ"}
        if lvds.values["dataFmt"] not in codes:
            err.raise_(lvds, "dataFmt", "must be 0 (off), 1 (ADC) or 4 (CP_ADC_CQ)")
        fmt = codes[lvds.values["dataFmt"]]
        enabled = fmt is not None
        header = lvds.values["enableHeader"] == 1
        software = lvds.values["enableSW"] == 1
    elif setprof is not None:
        words = {k: str(v).lower() for k, v in setprof.values.items()}
        for name in ("header", "swStream"):
            if words[name] not in ("enable", "disable"):
                err.raise_(setprof, name, "must be enable or disable")
        if words["dataFmt"] not in ("adc", "cp_adc", "adc_cp", "cp_adc_cq"):
            err.raise_(setprof, "dataFmt", "must be ADC, CP_ADC, ADC_CP or CP_ADC_CQ")
        enabled, fmt = True, words["dataFmt"].upper()
        header = words["header"] == "enable"
        software = words["swStream"] == "enable"
    return StreamFormat(
        device=dev.name,
        lanes=dev.lvds_lanes,
        adc_bits=16,
        iq_swap=None if buf is None else buf.values["SampleSwap"],
        channel_interleave=None if buf is None else buf.values["ChanInterleave"],
        lvds_enabled=enabled,
        lvds_header=header,
        lvds_data_format=fmt,
        lvds_software=software,
    )


# --- writing ---------------------------------------------------------------------------------
def ti_cfg_from_radar_config(config: RadarConfig, device: str = "xwr14xx") -> str:
    """The ``.cfg`` text that configures ``device`` for ``config`` (newline-terminated lines).

    A config imported from a ``.cfg`` (``extra["ti_cfg"]["commands"]``) gives its own command
    sequence back: channelCfg, profileCfg, chirpCfg and frameCfg are rendered from the fields
    (a line whose values did not change is kept as it was), every other line is kept as
    imported.  Any other config gets the SDK sequence of ``device``'s firmware (sensorStop,
    flushCfg, dfeDataOutputMode 1, channelCfg, adcCfg 2 1, ..., sensorStart).  The text is
    parsed back before it is returned; a config the device cannot run raises
    :class:`TiCfgError` naming the field."""
    dev = _device(device)
    derived = _derived_lines(config, dev)
    stored = config.extra.get("ti_cfg") if isinstance(config.extra, dict) else None
    commands = stored.get("commands") if isinstance(stored, dict) else None
    if isinstance(commands, list) and all(isinstance(c, str) for c in commands) and commands:
        lines = _merge(commands, derived)
        header: list[str] = []
    else:
        lines = _canonical(derived, dev)
        header = _header(config, dev)
    text = "\n".join(header + lines) + "\n"
    back = parse_ti_cfg(text, source="exported cfg", device=dev.name).config
    changed = [
        n for n in MAP_FIELDS if n != "num_angle_bins" and getattr(back, n) != getattr(config, n)
    ]
    if changed:  # pragma: no cover - the renderer writes exact decimals
        raise TiCfgError(f"the exported cfg does not read back to the config's {changed[0]}")
    return text


def _derived_lines(config: RadarConfig, dev: TiDevice) -> dict[str, list[str]]:
    """channelCfg, profileCfg, chirpCfg (one per TX) and frameCfg of ``config``."""
    if config.num_tx > len(dev.azimuth_tx):
        raise TiCfgError(
            f"num_tx {config.num_tx}: {dev.name} has {len(dev.azimuth_tx)} azimuth TX "
            "(channelCfg txChannelEn)"
        )
    if config.num_rx > dev.num_rx or (config.num_tx > 1 and config.num_rx != dev.num_rx):
        raise TiCfgError(
            f"num_rx {config.num_rx}: {dev.name} has {dev.num_rx} RX, all of them needed with "
            "more than one TX (channelCfg rxChannelEn)"
        )
    ksps = Decimal(repr(config.sample_rate_hz)).scaleb(-3)
    if ksps != ksps.to_integral_value():
        raise TiCfgError(
            f"sample_rate_hz {config.sample_rate_hz:g}: profileCfg digOutSampleRate takes whole "
            "ksps"
        )
    hpf = [code for code, hz in HPF1_HZ.items() if hz == config.if_highpass_hz]
    if not hpf:
        raise TiCfgError(
            f"if_highpass_hz {config.if_highpass_hz:g}: profileCfg hpfCornerFreq1 takes 175, "
            "235, 350 or 700 kHz"
        )
    if config.num_chirps > 255:
        raise TiCfgError(f"num_chirps {config.num_chirps}: frameCfg numLoops takes 1-255")
    stored = config.extra.get("ti_cfg") if isinstance(config.extra, dict) else None
    unmapped = stored.get("unmapped") if isinstance(stored, dict) else None
    u: dict[str, Any] = {
        "profileId": 0,
        "txOutPower": 0,
        "txPhaseShifter": 0,
        "txStartTime_us": 1.0,
        "hpfCornerFreq2": 0,
        "rxGain": 30,
        "numFrames": 0,
        "triggerSelect": 1,
        "frameTriggerDelay_ms": 0.0,
    }
    if isinstance(unmapped, dict):
        u.update({k: v for k, v in unmapped.items() if k in u and v is not None})
    tx = dev.azimuth_tx[: config.num_tx]
    rx_mask = (1 << config.num_rx) - 1
    tx_mask = sum(1 << t for t in tx)
    period_ms = (Decimal(1000) / Decimal(repr(config.frame_rate_hz))).quantize(Decimal("1e-6"))
    profile = " ".join(
        [
            "profileCfg",
            str(u["profileId"]),
            _dec(config.start_frequency_hz, -9),
            _dec(config.idle_time_s, 6),
            _dec(config.adc_start_time_s, 6),
            _dec(config.ramp_end_time_s, 6),
            str(u["txOutPower"]),
            str(u["txPhaseShifter"]),
            _dec(config.slope_hz_per_s, -12),
            _dec(float(u["txStartTime_us"]), 0),
            str(config.num_samples),
            _dec(config.sample_rate_hz, -3),
            str(hpf[0]),
            str(u["hpfCornerFreq2"]),
            str(u["rxGain"]),
        ]
    )
    chirps = [f"chirpCfg {i} {i} {u['profileId']} 0 0 0 0 {1 << t}" for i, t in enumerate(tx)]
    frame = (
        f"frameCfg 0 {config.num_tx - 1} {config.num_chirps} {u['numFrames']} "
        f"{_fmt_dec(period_ms)} {u['triggerSelect']} {_dec(float(u['frameTriggerDelay_ms']), 0)}"
    )
    return {
        "channelCfg": [f"channelCfg {rx_mask} {tx_mask} 0"],
        "profileCfg": [profile],
        "chirpCfg": chirps,
        "frameCfg": [frame],
    }


def _canonical(derived: dict[str, list[str]], dev: TiDevice) -> list[str]:
    lines = ["sensorStop", "flushCfg", "dfeDataOutputMode 1", *derived["channelCfg"]]
    lines.append("adcCfg 2 1")
    if dev.firmware == "mmw_demo":
        lines.append("adcbufCfg -1 0 1 1 1")
    lines += [*derived["profileCfg"], *derived["chirpCfg"], *derived["frameCfg"]]
    lines.append(f"lowPower 0 {dev.low_power_adc}")
    if dev.firmware == "lvds_stream":
        # the SDK's xwr14xx lvds_stream firmware: ADC buffer (complex, Q in the LSB,
        # non-interleaved, 1 chirp), then the LVDS session: no header, ADC data, no SW session
        lines += ["testFmkCfg 0 1 1 1", "setProfileCfg disable ADC disable"]
    else:
        lines.append("lvdsStreamCfg -1 0 1 0")
    lines.append("sensorStart")
    return lines


def _merge(commands: list[str], derived: dict[str, list[str]]) -> list[str]:
    """The imported command lines with the derived ones re-rendered (a line whose values did
    not change keeps its text)."""
    out: list[str] = []
    placed: set[str] = set()
    for text in commands:
        name = text.split()[0] if text.split() else ""
        if name not in derived:
            out.append(text)
            continue
        if name in placed:
            continue
        placed.add(name)
        old = [c for c in commands if c.split()[:1] == [name]]
        same = [_values(c) for c in old] == [_values(c) for c in derived[name]]
        out += old if same else derived[name]
    for name in _DERIVED:  # an imported list always has them; a hand-made extra may not
        if name not in placed:
            index = next((i for i, c in enumerate(out) if c.split()[:1] == ["sensorStart"]), None)
            at = len(out) if index is None else index
            out[at:at] = derived[name]
    return out


def _values(line: str) -> list[Any]:
    """The numeric values of a command line (so ``77`` and ``77.0`` compare equal)."""
    out: list[Any] = []
    for token in line.split()[1:]:
        try:
            out.append(Decimal(token))
        except InvalidOperation:
            out.append(token)
    return out


def _header(config: RadarConfig, dev: TiDevice) -> list[str]:
    tx = ", ".join(f"TX{t}" for t in dev.azimuth_tx[: config.num_tx])
    fw = {
        "lvds_stream": "the SDK's xwr14xx lvds_stream firmware (raw ADC over LVDS)",
        "mmw_demo": "the SDK's out-of-box demo with LVDS streaming",
    }[dev.firmware]
    return [
        "% TI mmWave SDK CLI configuration, written by `radar-repr config export-ti`",
        f"% {dev.name}: {fw}, {dev.lvds_lanes} LVDS lanes",
        f"% {config.num_chirps} chirps per TX x {config.num_tx} TX ({tx}) x {config.num_rx} RX "
        f"x {config.num_samples} complex samples, {config.frame_rate_hz:g} Hz",
        f"% range bin {config.range_resolution_m:.4f} m, max range {config.max_range_m:.2f} m, "
        f"max velocity {config.max_velocity_mps:.2f} m/s",
    ]


# --- helpers ---------------------------------------------------------------------------------
def _device(device: str) -> TiDevice:
    dev = DEVICES.get(str(device).lower())
    if dev is None:
        raise TiCfgError(f"unknown device {device!r}; choose one of {', '.join(DEVICES)}")
    return dev


def _scaled(value: Decimal, exponent: int) -> float:
    """``value * 10**exponent`` as the nearest float (exact decimal scaling)."""
    return float(value.scaleb(exponent))


def _dec(value: float, exponent: int) -> str:
    """``value * 10**exponent`` as the shortest decimal text that reads back to ``value``."""
    return _fmt_dec(Decimal(repr(float(value))).scaleb(exponent))


def _fmt_dec(value: Decimal) -> str:
    text = format(value.normalize(), "f")
    return "0" if text in ("-0", "") else text


def _ghz(hz: float) -> str:
    return f"{hz / 1e9:g} GHz"


def _tx_names(mask: int) -> str:
    return ", ".join(f"TX{t}" for t in range(mask.bit_length()) if mask >> t & 1)
