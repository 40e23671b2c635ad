"""The live view (msg_docs/visualizer.md): the scene maths, the Foxglove server as a WebSocket
client sees it (subprotocol, advertise, subscribe, binary message data), the packaged layout,
and ``visualize:=true`` on the composed graph."""

from __future__ import annotations

import asyncio
import base64
import json
import math
import socket
import struct
import threading
import time
from pathlib import Path

import pytest

from pendulum_ros.analysis import scene
from pendulum_ros.params import load_system
from pendulum_ros.plant.geometry import RigGeometry

websockets = pytest.importorskip("websockets")
pytest.importorskip("foxglove")

from graph_helpers import Graph  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
#: What foxglove-sdk 0.30's server accepts (it refuses a client offering only foxglove.websocket.v1)
SUBPROTOCOL = "foxglove.sdk.v1"
TOPICS = {"/tf", "/scene", "/joint_states", "/state_estimate", "/command", "/mode"}


# ------------------------------------------------------------------ scene maths (no server)
def _rotate(q, v):
    """v rotated by the unit quaternion q = (x, y, z, w)."""
    x, y, z, w = q
    # v' = v + 2 w (u x v) + 2 u x (u x v), u = (x, y, z)
    ux = (y * v[2] - z * v[1], z * v[0] - x * v[2], x * v[1] - y * v[0])
    uux = (y * ux[2] - z * ux[1], z * ux[0] - x * ux[2], x * ux[1] - y * ux[0])
    return tuple(v[i] + 2.0 * w * ux[i] + 2.0 * uux[i] for i in range(3))


def _compose_tip(geom, p, phi):
    base, pend = scene.rig_transforms(geom, p, phi)
    in_base = tuple(a + b for a, b in zip(pend.translation, _rotate(pend.rotation, (0.0, 0.0, -geom.pendulum_length))))
    return tuple(a + b for a, b in zip(base.translation, _rotate(base.rotation, in_base)))


@pytest.mark.parametrize("system", ["linear", "rotary"])
def test_the_frames_put_the_pendulum_tip_where_the_angles_say(system):
    rig = load_system(system)
    geom = RigGeometry.from_rig(rig)
    L = geom.pendulum_length
    assert L == pytest.approx(9.80665 / rig.model.omega_n**2)  # the equivalent simple pendulum
    r = geom.arm_radius
    assert r == (0.0 if system == "linear" else pytest.approx(rig.model.K2 * L))
    for p, phi in [(0.0, 0.0), (0.3, math.pi), (-0.2, 0.5 * math.pi), (1.1, -2.0), (-3.0, 7.9)]:
        assert _compose_tip(geom, p, phi) == pytest.approx(geom.bob(p, phi), abs=1e-12)
    # phi = 0 hangs below the pivot, phi = pi stands above it
    assert geom.bob(0.0, 0.0)[2] == pytest.approx(-L)
    assert geom.bob(0.0, math.pi)[2] == pytest.approx(L)
    if system == "linear":  # the cart carries the pivot; +phi/2 swings the tip to +x (counter-clockwise from -y)
        assert geom.bob(0.4, 0.0)[0] == pytest.approx(0.4)
        assert geom.bob(0.0, 0.5 * math.pi)[0] == pytest.approx(L)
    else:  # the arm carries the pivot round the z axis
        assert geom.bob(0.5 * math.pi, 0.0)[:2] == pytest.approx((0.0, r))
    frames = {s.frame for s in scene.rig_shapes(geom)}
    assert frames == {"world", geom.joints[0], "pendulum"}
    rail = [s for s in scene.rig_shapes(geom) if s.name == "rail"]
    assert [s.size[0] for s in rail] == ([2.0 * rig.travel_limit] if system == "linear" else [])


def test_mode_text_number_and_wrapped_angle():
    assert scene.mode_values("balance dynamic") == {
        "mode": "balance",
        "number": 3,
        "controller": "dynamic",
        "text": "balance dynamic",
    }
    assert scene.mode_values("fault (estimator silent) lqr")["mode"] == "fault"
    assert scene.mode_values("fault (estimator silent) lqr")["number"] == 5
    assert scene.mode_values("nonsense")["number"] == 255  # as supervisor/mode_id says of no mode
    assert scene.mode_values("")["number"] == 255
    for phi, want in [
        (math.pi, 0.0),
        (-math.pi, 0.0),
        (3 * math.pi + 0.1, 0.1),
        (0.0, -math.pi),
        (math.pi - 0.2, -0.2),
    ]:
        assert scene.wrap_upright(phi) == pytest.approx(want)


def test_throttle_passes_at_most_rate_per_second():
    th = scene.Throttle(30.0)
    passed = sum(th.due(k * 1e-3) for k in range(1000))  # 1 kHz for one second
    assert 29 <= passed <= 31
    with pytest.raises(ValueError):
        scene.Throttle(0.0)


# ------------------------------------------------------------------ a Foxglove WebSocket client
def _proto_decoder(channel):
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    fds = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(channel["schema"]))
    pool = descriptor_pool.DescriptorPool()
    for f in fds.file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(channel["schemaName"])).FromString


async def _collect(port: int, done, timeout: float):
    """Connect, subscribe to every advertised channel, decode each binary message until
    ``done(last, counts)`` (last: topic -> newest decoded message). Returns (advertised, last, counts)."""
    end = time.monotonic() + timeout
    while True:
        try:
            ws = await websockets.connect(
                f"ws://127.0.0.1:{port}", subprotocols=[SUBPROTOCOL], open_timeout=5, close_timeout=1
            )
            break
        except OSError:
            if time.monotonic() > end:
                raise
            await asyncio.sleep(0.2)
    advertised, decoders, last, counts = {}, {}, {}, {}
    async with ws:
        assert ws.subprotocol == SUBPROTOCOL
        while not (advertised and done(last, counts)):
            left = end - time.monotonic()
            if left <= 0:
                break
            try:
                m = await asyncio.wait_for(ws.recv(), left)
            except asyncio.TimeoutError:
                break
            if isinstance(m, str):
                op = json.loads(m)
                if op["op"] == "advertise":
                    subs = []
                    for ch in op["channels"]:
                        advertised[ch["topic"]] = ch
                        decoders[ch["id"]] = (
                            ch["topic"],
                            _proto_decoder(ch) if ch["encoding"] == "protobuf" else lambda b: json.loads(b),
                        )
                        subs.append({"id": ch["id"], "channelId": ch["id"]})
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                continue
            assert m[0] == 0x01  # MessageData: opcode, subscription id (u32), log time (u64), payload
            (sub,) = struct.unpack_from("<I", m, 1)
            topic, decode = decoders[sub]
            last[topic] = decode(m[13:])
            counts[topic] = counts.get(topic, 0) + 1
    return advertised, last, counts


def test_live_view_serves_the_scene_and_plots_to_a_websocket_client():
    from pendulum_ros.analysis.live_view import LiveView

    geom = RigGeometry.from_rig(load_system("linear"))
    view = LiveView(geom, port=0)
    epoch = 1_797_352_362_875_000_000  # a real-time driver's run start on the ROS clock [ns]
    view.set_epoch(epoch)
    stop = threading.Event()

    def feed():
        k = 0
        while not stop.is_set():  # stamps 1.5 s into the run: the plots' t is run time
            view.show_joint_states(epoch + 1_500_000_000 + k, 0.3, 2.0, -0.25)
            view.show_estimate(epoch + 1_500_000_000 + k, (0.1, 0.3, -0.2, 2.0))
            view.show_command(epoch + 1_500_000_000 + k, 0.125)
            view.show_mode("balance lqr")
            k += 1
            time.sleep(0.02)

    feeder = threading.Thread(target=feed, daemon=True)
    feeder.start()
    try:
        advertised, last, _counts = asyncio.run(_collect(view.port, lambda last, _n: set(last) == TOPICS, 20.0))
    finally:
        stop.set()
        feeder.join(5)
        view.close()
    assert set(advertised) == TOPICS
    assert (advertised["/tf"]["encoding"], advertised["/tf"]["schemaName"]) == ("protobuf", "foxglove.FrameTransforms")
    assert (advertised["/scene"]["encoding"], advertised["/scene"]["schemaName"]) == (
        "protobuf",
        "foxglove.SceneUpdate",
    )
    js_schema = json.loads(advertised["/joint_states"]["schema"])
    assert advertised["/joint_states"]["encoding"] == "json"
    assert set(js_schema["properties"]) == {"t", "cart", "pendulum", "phi_minus_pi", "u_held"}
    assert set(last) == TOPICS
    assert last["/joint_states"]["cart"] == 0.3 and last["/joint_states"]["u_held"] == -0.25
    assert last["/joint_states"]["phi_minus_pi"] == pytest.approx(2.0 - math.pi)
    assert last["/joint_states"]["t"] == pytest.approx(1.5, abs=1e-3)
    assert last["/state_estimate"]["cart_velocity"] == 0.1 and last["/state_estimate"]["pendulum_velocity"] == -0.2
    assert last["/command"]["u"] == 0.125
    assert last["/state_estimate"]["t"] == pytest.approx(1.5, abs=1e-3) == last["/command"]["t"]
    assert (last["/mode"]["mode"], last["/mode"]["number"], last["/mode"]["controller"]) == ("balance", 3, "lqr")
    tf = {t.child_frame_id: t for t in last["/tf"].transforms}
    assert (tf["cart"].parent_frame_id, tf["pendulum"].parent_frame_id) == ("world", "cart")
    assert tf["cart"].translation.x == pytest.approx(0.3)
    want = scene.rig_transforms(geom, 0.3, 2.0)[1].rotation
    got = tf["pendulum"].rotation
    assert (got.x, got.y, got.z, got.w) == pytest.approx(want)
    entities = {e.id: e.frame_id for e in last["/scene"].entities}
    assert entities == {"rail": "world", "cart": "cart", "rod": "pendulum", "bob": "pendulum"}


def test_the_packaged_layout_is_the_live_views_and_names_its_channels():
    from pendulum_ros.analysis.live_view import LAYOUT_FILE, layout_json, plot_schemas

    shipped = (REPO / "config" / LAYOUT_FILE).read_text()
    assert shipped == layout_json()  # regenerate: python -c "...live_view import layout_json" > config/...
    paths = [s["value"] for s in _find(json.loads(shipped), "value") if isinstance(s.get("value"), str)]
    fields = {f"{t}.{f}" for j in ("cart", "arm") for t, s in plot_schemas(j).items() for f in s["properties"]}
    assert paths and set(paths) <= fields
    panels = {p["panelType"] for p in _find(json.loads(shipped), "panelType")}
    assert {"ThreeDee", "Plot", "StateTransitions"} <= panels


def _find(node, key):
    if isinstance(node, dict):
        if key in node:
            yield node
        for v in node.values():
            yield from _find(v, key)
    elif isinstance(node, list):
        for v in node:
            yield from _find(v, key)


# ------------------------------------------------------------------ the composed graph with visualize:=true
def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_composed_graph_with_visualize_serves_the_run_and_takes_the_visualizer_down(tmp_path):
    port = _free_port()
    args = ["-p", "system:=linear", "-p", "lockstep:=true", "-p", "duration:=120.0"]
    with Graph(tmp_path) as g:
        graph = g.start(
            "graph", "supervisor", "--ros-args", *args, "-p", "visualize:=true", "-p", f"visualize_port:={port}"
        )

        def balanced(last, counts):
            mode, js = last.get("/mode"), last.get("/joint_states")
            up = bool(js and js["t"] > 3.0 and abs(js["phi_minus_pi"]) < 0.2)  # balancing for 1.5 s of rig time
            live = counts.get("/joint_states", 0) >= 3 and counts.get("/tf", 0) >= 3  # throttled, but live
            return bool(up and live and mode and mode["mode"] == "balance")

        advertised, last, counts = asyncio.run(_collect(port, balanced, 90.0))
        assert set(advertised) == TOPICS, graph.tail()
        assert balanced(last, counts), (last, counts, graph.tail())
        assert last["/mode"]["number"] == 3
        graph.signal(2)  # SIGINT: the graph ends its run and stops its visualizer
        assert graph.wait(30.0) == 0, graph.tail()
    with pytest.raises(OSError):  # nobody serves the port any more
        socket.create_connection(("127.0.0.1", port), timeout=2).close()
