"""Against the firmware, under QEMU (``mps2-an386``) and in ``host-sim device`` (every
test runs on both; ``conftest.py``): the handshake's constants, a full session to the
end of the path, the state at rest and on demand, E-stop, refused poses, a wrong schema
hash, a wrong key, and host-sim's own poses replayed to its digest."""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Sequence

import pytest

from rcm_host import (
    PROTOCOL_VERSION,
    SCHEMA_HASH,
    Ack,
    ConfigField,
    Configure,
    Hello,
    KeyMismatch,
    Nack,
    NackError,
    NackKind,
    Phase,
    Pose,
    Report,
    Session,
    State,
    Status,
    Twist,
    What,
)
from rcm_host.plant import KinematicRobot, TwistDigest, paper_initial_pose
from rcm_host.device import Device

from conftest import WORKSPACE

#: The paper's defaults, with the tissue speed doubled to keep the run short.
CONFIG = Configure(v_tissue_m_s=0.002)
#: A 20 mm straight line along +y of the insertion frame from R, 2 mm apart.
PATH = [(0.0, 0.002 * k, 0.0) for k in range(11)]
PERIOD_US = round(CONFIG.period_s * 1e6)
T0_US = 1_000_000


def opened(session: Session) -> KinematicRobot:
    session.open(CONFIG, PATH)
    return paper_initial_pose(CONFIG.incision_point_world_m)


def run_periods(session: Session, robot: KinematicRobot, n: int, t_us: int) -> int:
    for _ in range(n):
        r = session.step(t_us, robot.position_m, robot.orientation_wxyz)
        assert r.nack is None, r
        robot.apply(r.twist.v_ee, r.twist.w_ee, CONFIG.period_s)
        t_us += PERIOD_US
    return t_us


def is_zero(t: Twist) -> bool:
    return all(c == 0.0 for c in t.v_ee + t.w_ee)


def test_ready_speaks_this_packages_protocol(session: Session) -> None:
    assert session.ready == Hello(PROTOCOL_VERSION, SCHEMA_HASH)
    assert session.hello() == Hello(PROTOCOL_VERSION, SCHEMA_HASH)


def test_full_session_to_the_end_of_the_path(session: Session, board: Device) -> None:
    robot = opened(session)
    digest = TwistDigest()
    t_us = T0_US
    phases: list[Phase] = []
    started = time.monotonic()
    done_at = None
    for k in range(3000):
        r = session.step(t_us, robot.position_m, robot.orientation_wxyz)
        assert r.nack is None, r
        assert r.twist.seq == k + 1 and r.twist.t_us == t_us
        tel = r.telemetry
        assert tel is not None and tel.seq == k + 1  # telemetry_every = 1
        if not phases or phases[-1] != tel.phase:
            phases.append(tel.phase)
        digest.update(r.twist.v_ee, r.twist.w_ee)
        robot.apply(r.twist.v_ee, r.twist.w_ee, CONFIG.period_s)
        t_us += PERIOD_US
        if tel.phase == Phase.INSERTION:
            assert tel.rcm_error < 1e-4
        if tel.state == State.DONE or tel.phase == Phase.DONE:
            done_at = k
            break
    assert done_at is not None, "the path did not end in 3000 periods"
    assert phases == [Phase.APPROACH, Phase.INSERTION, Phase.DONE]
    # Approach ~70 s, then 20 mm at 2 mm/s.
    assert 700 < done_at < 900
    tip = robot.tip(CONFIG.tool_length_m)
    # The tip is 20 mm past R along the tool axis it had when it went in.
    r_ = CONFIG.incision_point_world_m
    assert abs(math.dist(tip, r_) - 0.02) < 2e-4
    # Done: every twist zero, and no step runs: each pose gets the state with it.
    after = session.step(t_us, robot.position_m, robot.orientation_wxyz)
    assert is_zero(after.twist) and after.telemetry is None
    done = Status(State.DONE, Phase.DONE, True, done_at + 1)
    assert after.status == done and after.state == State.DONE
    assert session.status() == done
    session.stop()
    # Shutdown: Ack, then the Report, then the device exits with 0.
    report = session.shutdown()
    assert isinstance(report, Report)
    assert report.auth_refused == 0 and report.rx_overruns == 0 and report.tx_frames_dropped == 0
    if board.name == "QEMU":  # host-sim's device has no board to measure
        assert report.pose_to_twist.count > 0
    assert board.wait(10.0) == 0
    print(f"{done_at + 1} periods in {time.monotonic() - started:.1f} s, twist digest {digest.hexdigest()}")


def test_estop_latches(session: Session) -> None:
    robot = opened(session)
    t_us = run_periods(session, robot, 20, T0_US)
    replies = session.estop()
    assert isinstance(replies[-1], Ack) and replies[-1].what == What.ESTOP
    twists = [m for m in replies if isinstance(m, Twist)]
    assert twists and all(is_zero(t) for t in twists)
    # Latched: every pose gets a zero twist and Nack(Latched).
    for _ in range(3):
        r = session.step(t_us, robot.position_m, robot.orientation_wxyz)
        assert is_zero(r.twist)
        assert r.nack is not None and r.nack.kind == NackKind.LATCHED
        t_us += PERIOD_US
    # Reset clears the latch: Armed again, and Start resumes (still approaching).
    session.reset()
    session.start()
    r = session.step(t_us, robot.position_m, robot.orientation_wxyz)
    assert r.nack is None and not is_zero(r.twist)


def test_status_on_demand(session: Session) -> None:
    """``GetStatus``: refused before ``Hello``, then the state in every state, latched or
    not, changing nothing."""
    with pytest.raises(NackError) as e:
        session.status()
    assert e.value.what == What.GET_STATUS and e.value.reason.kind == NackKind.NO_HELLO
    session.hello()
    assert session.status() == Status(State.IDLE, Phase.APPROACH, False, 0)
    robot = opened(session)
    assert session.status() == Status(State.RUNNING, Phase.APPROACH, False, 0)
    run_periods(session, robot, 3, T0_US)
    assert session.status() == Status(State.RUNNING, Phase.APPROACH, False, 3)
    session.estop()
    assert session.status().state == State.ESTOP
    assert session.status().state == State.ESTOP


def test_estop_as_the_documents_bytes(session: Session) -> None:
    robot = opened(session)
    t_us = run_periods(session, robot, 5, T0_US)
    session.send_raw(bytes.fromhex("00 01 06 07 5c 87 bd df 00"))
    got: list[object] = []
    while not (got and isinstance(got[-1], Ack)):
        m = session.receive(5.0)
        assert m is not None
        got.append(m)
    assert got[-1] == Ack(What.ESTOP)
    assert all(is_zero(m) for m in got if isinstance(m, Twist))
    r = session.step(t_us, robot.position_m, robot.orientation_wxyz)
    assert r.nack is not None and r.nack.kind == NackKind.LATCHED


def refused(session: Session, t_us: int, position: Sequence[float], q: Sequence[float], kind: NackKind) -> None:
    r = session.step(t_us, position, q)
    assert r.nack is not None and r.nack.kind == kind, r
    assert r.twist.seq == session.next_seq - 1
    assert is_zero(r.twist)


def test_refused_poses(session: Session) -> None:
    robot = opened(session)
    t_us = run_periods(session, robot, 5, T0_US)
    w, x, y, z = robot.orientation_wxyz
    refused(session, t_us, robot.position_m, (2 * w, 2 * x, 2 * y, 2 * z), NackKind.NOT_UNIT_QUATERNION)
    t_us += PERIOD_US
    px, py, pz = robot.position_m
    refused(session, t_us, (math.nan, py, pz), robot.orientation_wxyz, NackKind.NON_FINITE_POSE)
    t_us += PERIOD_US
    # A refused pose never becomes the reference: the run goes on.
    run_periods(session, robot, 5, t_us)
    # seq not increasing.
    r = session.pose(Pose(session.next_seq - 1, t_us + 10 * PERIOD_US, 0, robot.position_m, robot.orientation_wxyz))
    assert r.nack is not None and r.nack.kind in (NackKind.SEQUENCE_NOT_INCREASING,), r
    # Stale: older than pose_timeout_us.
    r = session.pose(Pose(session.next_seq, t_us + 11 * PERIOD_US, CONFIG.pose_timeout_us + 1, robot.position_m,
                          robot.orientation_wxyz))
    assert r.nack is not None and r.nack.kind == NackKind.STALE_POSE, r
    assert is_zero(r.twist)


def test_wrong_schema_hash(session: Session) -> None:
    wrong = Hello(PROTOCOL_VERSION, SCHEMA_HASH ^ 1)
    with pytest.raises(NackError) as e:
        session.hello(wrong)
    assert e.value.what == What.HELLO
    assert e.value.reason.kind == NackKind.SCHEMA_MISMATCH
    assert e.value.reason["device"] == SCHEMA_HASH
    # Everything but Hello and EStop is refused until a good Hello.
    with pytest.raises(NackError) as e:
        session.configure(CONFIG)
    assert e.value.reason.kind == NackKind.NO_HELLO
    session.hello()
    session.configure(CONFIG)


def test_wrong_protocol_version(session: Session) -> None:
    with pytest.raises(NackError) as e:
        session.hello(Hello(PROTOCOL_VERSION + 1, SCHEMA_HASH))
    assert e.value.reason.kind == NackKind.PROTOCOL_VERSION_MISMATCH
    assert e.value.reason["device"] == PROTOCOL_VERSION


def test_another_key_is_named(board: Device) -> None:
    other = bytes(b ^ 0x5A for b in board.key)
    s = Session(board.sock, other, reply_timeout_s=0.3, retries=1)
    with pytest.raises(KeyMismatch):
        s.wait_ready(1.0)  # the sealed Ready does not open either...
    with pytest.raises(KeyMismatch):
        s.hello()


def test_options_encode_as_the_device_reads_them(session: Session) -> None:
    """`Configure` with every `Option` set is acknowledged (the field order is the Rust
    struct's: `incision` last)."""
    from rcm_host.messages import Estimator, IncisionMotion

    session.hello()
    session.configure(Configure(estimator=Estimator(0.02, 1e-3, 1e-2, 1.0, 0.0, 0.0),
                                incision=IncisionMotion(2.6e-5, 0.05, 0.5, True), telemetry_every=5))
    session.upload(PATH)
    session.start()


def test_invalid_config_is_named(session: Session) -> None:
    session.hello()
    with pytest.raises(NackError) as e:
        session.configure(Configure(beta_per_s=-25.0))  # outside (−2/Ts, 0)
    assert e.value.reason.kind == NackKind.INVALID_CONFIG
    assert e.value.reason["field"] == ConfigField.BETA


def test_same_twists_as_host_sim(session: Session, host_sim: str) -> None:
    """The built-in ``polyline`` scenario at 5 mm/s, closed by this package's plant against
    the QEMU firmware, commands bit for bit the twists host-sim's own closed loop does:
    the same ``twist_digest``. host-sim's conventions, followed here: the start pose is
    computed from R as f32, the plant integrates each twist over ``f64(f32(Ts))``,
    ``t_us = round(k · f64(f32(Ts)) · 1e6)`` from 0, and the digest covers every twist
    up to and including the one of the step that reports Done."""
    import csv
    import json
    import subprocess

    from rcm_host.postcard import f32

    v_tissue = 0.005
    out = subprocess.run([host_sim, "run", "--scenario", "polyline", "--v-tissue", str(v_tissue), "--json"],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    reference = json.loads(out.stdout)
    assert reference["reached_end"]

    with open(WORKSPACE / "scenarios/polyline.csv") as f:
        rows = [line for line in f if not line.lstrip().startswith("#")]
    points = [(float(r["x_m"]), float(r["y_m"]), float(r["z_m"])) for r in csv.DictReader(rows)]
    config = Configure(v_tissue_m_s=v_tissue)
    session.open(config, points)
    robot = paper_initial_pose(tuple(f32(c) for c in config.incision_point_world_m))
    ts = f32(config.period_s)
    digest = TwistDigest()
    for k in range(3000):
        r = session.step(round(k * ts * 1e6), robot.position_m, robot.orientation_wxyz)
        assert r.nack is None, r
        digest.update(r.twist.v_ee, r.twist.w_ee)
        robot.apply(r.twist.v_ee, r.twist.w_ee, ts)
        assert r.telemetry is not None
        if r.telemetry.phase == Phase.DONE:
            break
    else:
        pytest.fail("the path did not end")
    assert digest.hexdigest() == reference["twist_digest"]


def test_host_sims_poses_replayed_give_its_digest(session: Session, host_sim: str, tmp_path: Path) -> None:
    """The poses ``host-sim run --link serial`` sent (``--poses-out``: every pose as sent,
    each f32 as the shortest decimal of its f64), replayed to the device as they are,
    give its ``twist_digest``: lockstep twists depend on the poses alone."""
    import csv
    import json
    import subprocess

    v_tissue = 0.005
    poses_csv = tmp_path / "poses.csv"
    out = subprocess.run([host_sim, "run", "--scenario", "polyline", "--v-tissue", str(v_tissue), "--link", "serial",
                          "--json", "--poses-out", str(poses_csv)], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    reference = json.loads(out.stdout)
    with open(WORKSPACE / "scenarios/polyline.csv") as f:
        rows = [line for line in f if not line.lstrip().startswith("#")]
    points = [(float(r["x_m"]), float(r["y_m"]), float(r["z_m"])) for r in csv.DictReader(rows)]
    session.open(Configure(v_tissue_m_s=v_tissue), points)
    digest = TwistDigest()
    with open(poses_csv) as f:
        poses = list(csv.DictReader(f))
    assert len(poses) > 100
    for row in poses:
        assert row["incision_x_m"] == ""  # R is fixed in this scenario
        pose = Pose(int(row["seq"]), int(row["t_us"]), int(row["age_us"]),
                    tuple(float(row[f"position_{c}_m"]) for c in "xyz"),
                    tuple(float(row[f"orientation_{c}"]) for c in "wxyz"))
        r = session.pose(pose)
        assert r.nack is None, r
        digest.update(r.twist.v_ee, r.twist.w_ee)
    assert r.telemetry is not None and r.telemetry.phase == Phase.DONE
    assert digest.hexdigest() == reference["twist_digest"]
