"""Display in meshcat: a robot's trajectory, animated in a loop live in the browser
(:func:`show`) or in a standalone HTML file that opens offline (:func:`export_html`).

Both take a ddpkit problem (drawn from its ``problem.info``, with the goals of its terminal
frame costs as markers; the analytic cart-pole is drawn with :func:`cartpole_models`) or a
pair ``(robot_model, visual_model)``. meshcat is imported only when called. The live
server runs in a subprocess with every socket bound to 127.0.0.1 (meshcat 0.3 binds its
web server to every interface) until :func:`stop_server` or the end of the process.
"""

from __future__ import annotations

import atexit
import base64
import contextlib
import gzip
import io
import re
import subprocess
import sys
import warnings
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace
from typing import TYPE_CHECKING, Sequence

import numpy as np
import pinocchio as pin

from ddpkit.analytic import CartPoleModel
from ddpkit.costs import ResidualFramePlacement, ResidualFrameTranslation
from ddpkit.models import CARTPOLE_URDF
from ddpkit.problem import ShootingProblem
from ddpkit._checks import as_dt
from ddpkit.problems.info import problem_info

if TYPE_CHECKING:
    from pinocchio.visualize import MeshcatVisualizer


#: meshcat's server with its web server bound to 127.0.0.1 (its ZeroMQ socket already is).
_SERVER = """
import tornado.web
_listen = tornado.web.Application.listen
def _listen_local(self, port, address="127.0.0.1", **kwargs):
    return _listen(self, port, address, **kwargs)
tornado.web.Application.listen = _listen_local
from meshcat.servers.zmqserver import main
main()
"""

_server: dict = {}


@dataclass
class _Scene:
    """What a display draws; a marker is (placement, drawn as a frame too)."""

    model: pin.Model
    visual_model: pin.GeometryModel
    qs: np.ndarray
    dt: float
    markers: list[tuple[pin.SE3, bool]]


def cartpole_models() -> tuple[pin.Model, pin.GeometryModel]:
    """(robot_model, visual_model) of ddpkit/models/cartpole.urdf: joints ``cart_joint``
    (prismatic x) and ``pole_joint`` (revolute y); its configuration [p, theta] is the
    analytic cart-pole's x[:2]."""
    if not CARTPOLE_URDF.is_file():
        raise FileNotFoundError(f"{CARTPOLE_URDF} not found: the cart-pole URDF is package "
                                "data of ddpkit; reinstall ddpkit with its package data")
    return pin.buildModelsFromUrdf(str(CARTPOLE_URDF), geometry_types=pin.GeometryType.VISUAL)


def time_step(problem: ShootingProblem) -> float | None:
    """The time step of ``problem``'s nodes: ``problem.info.dt`` (set by the builders) or
    its first running model's ``dt``; None if neither exists."""
    return problem_info(problem).dt or getattr(problem.running_models[0], "dt", None)


def show(problem_or_models, xs, dt: float | None = None,
         markers: Sequence | None = None) -> MeshcatVisualizer:
    """Animate ``xs`` in this process's local meshcat server at one state per ``dt``
    seconds, in a loop (the viewer's Animations panel pauses and scrubs it), and print
    the viewer's URL.

    ``problem_or_models``: a ddpkit problem or ``(robot_model, visual_model)``. ``xs``:
    states (T, nq + nv) or configurations (T, nq). ``dt``: default the problem's time
    step. ``markers``: world positions (3,) drawn as red spheres and ``pin.SE3``
    placements drawn as frames; default the goals of the problem's terminal frame costs.
    Returns Pinocchio's ``MeshcatVisualizer`` on the server's scene.
    """
    scene = _scene(problem_or_models, xs, dt, markers)
    zmq_url, web_url = _start_server()
    with contextlib.redirect_stdout(io.StringIO()):  # meshcat prints the URL too
        viewer = _meshcat().Visualizer(zmq_url=zmq_url)
    for node in ("pinocchio", "markers"):  # one trajectory per scene
        viewer[node].delete()
    viz = _draw(viewer, scene)
    print(f"meshcat: open {web_url}")
    return viz


def export_html(problem_or_models, xs, path: str | Path, dt: float | None = None,
                markers: Sequence | None = None) -> Path:
    """Write the animation of :func:`show` (same arguments) to ``path`` as one HTML file
    that a browser opens offline: the viewer's JavaScript and every mesh are inlined.
    Starts no server; returns the path."""
    # Meshes are sent once (the animation only moves them), their Collada coordinates
    # rounded (_ROUNDING: a fraction of a pixel), and the viewer's script and each of
    # meshcat's commands gzipped, unzipped by the browser (DecompressionStream: Chrome 80,
    # Firefox 113, Safari 16.4): the Panda reaching animation takes 2.9 MB instead of 15.
    scene = _scene(problem_or_models, xs, dt, markers)
    viewer = _meshcat().Visualizer(window=_OfflineWindow())
    _draw(viewer, scene)
    html = _compressed_page(viewer.static_html())
    Path(path).write_text(html, encoding="utf-8")
    return Path(path)


def stop_server() -> None:
    """Stop the meshcat server of :func:`show` (no-op if none runs); the next ``show``
    starts a new one."""
    proc = _server.pop("proc", None)
    _server.clear()
    if proc is None:
        return
    proc.terminate()
    try:
        proc.wait(timeout=5)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


atexit.register(stop_server)


def _meshcat():
    """meshcat, imported without its server's DeprecationWarning (of zmq.eventloop.ioloop)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        import meshcat
        import meshcat.servers.zmqserver  # noqa: F401  (the offline window's handler)

    return meshcat


def _start_server() -> tuple[str, str]:
    """(zmq_url, web_url) of this process's local meshcat server, started on first use."""
    if not _server:
        _server["proc"] = proc = subprocess.Popen(
            [sys.executable, "-u", "-c", _SERVER], stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL, start_new_session=True, text=True)
        while not {"zmq_url", "web_url"} <= _server.keys():
            line = proc.stdout.readline()
            if not line:
                stop_server()
                raise RuntimeError(f"the meshcat server exited with code {proc.returncode}")
            key, _, value = line.strip().partition("=")
            if key in ("zmq_url", "web_url"):
                _server[key] = value
    return _server["zmq_url"], _server["web_url"]


class _OfflineWindow:
    """A meshcat window that runs the server's handler (``ZMQWebSocketBridge.handle_zmq``)
    in process: it keeps the scene and writes its static HTML, which inlines the viewer's
    JavaScript, exactly as the server would."""

    def __init__(self) -> None:
        from meshcat.servers.tree import SceneTree

        self.tree = SceneTree()
        self._replies: list[bytes] = []
        self.zmq_socket = SimpleNamespace(send=self._replies.append)

    def send(self, command) -> None:
        import umsgpack

        data = command.lower()
        mesh = data.get("object", {}).get("object", {}) if data["type"] == "set_object" else {}
        if mesh.get("type") == "_meshfile_object" and mesh.get("format") == "dae":
            mesh["data"] = _compact_dae(mesh["data"])
        self._handle([data["type"].encode(), data["path"].encode(), umsgpack.packb(data)])

    def get_scene(self) -> str:
        return self._handle([b"get_scene"]).decode("utf-8")

    def forward_to_websockets(self, frames) -> None:  # no browser is connected
        pass

    def _handle(self, frames: list[bytes]) -> bytes:
        _meshcat().servers.zmqserver.ZMQWebSocketBridge.handle_zmq(self, frames)
        return self._replies.pop()


#: A Collada array of floats; its id tells positions from normals.
_FLOAT_ARRAY = re.compile(r"(<float_array[^>]*>)([^<]*)<")
#: Rounding of the arrays (step, decimals printed): positions (m) to 0.5 mm, at most
#: 0.25 mm off, an eighth of a pixel when the whole Panda fills an 800-pixel view; the
#: (per-face) normals to 0.02, at most 0.6 degrees off. Other arrays stay as they are.
_ROUNDING = {"positions": (5e-4, 4), "normals": (2e-2, 2)}


def _compact_dae(text: str) -> str:
    """A Collada mesh with its positions and normals rounded (:data:`_ROUNDING`) and the
    whitespace between its elements removed: what gzip then makes 4 times smaller."""
    def rounded(match: re.Match) -> str:
        head, body = match.groups()
        kind = [key for key in _ROUNDING if f"-{key}-" in head]
        if not kind:
            return match.group(0)
        step, digits = _ROUNDING[kind[0]]
        values = np.round(np.array(body.split(), dtype=float) / step) * step + 0.0  # no -0
        return head + " ".join(f"{v:.{digits}f}".rstrip("0").rstrip(".") for v in values) + "<"

    return re.sub(r">\s+<", "><", _FLOAT_ARRAY.sub(rounded, text))


#: meshcat's static HTML: its viewer's script, then one fetch per command.
_VIEWER_JS = re.compile(r"<script>\s*(.*?)\s*</script>", re.S)
_COMMAND = re.compile(r'fetch\("data:application/octet-binary;base64,([A-Za-z0-9+/=]+)"\)')
#: The page: the viewer's script and each command gzipped, unzipped by the browser, run in
#: order (meshcat's separate fetches may end in any order: an animation must not arrive
#: before its objects). ``viewer`` is global, as in meshcat's page.
_PAGE = """<!DOCTYPE html>
<html>
<head><meta charset="utf-8"><title>MeshCat</title>
<style>body {{margin: 0;}} #meshcat-pane {{width: 100vw; height: 100vh; overflow: hidden;}}
</style></head>
<body>
<div id="meshcat-pane"></div>
<script>
const unzip = data => fetch("data:application/gzip;base64," + data).then(
    res => new Response(res.body.pipeThrough(new DecompressionStream("gzip"))));
const viewerScript = "{script}";
const commands = [
{commands}];
var viewer;
(async () => {{
    const script = document.createElement("script");
    script.textContent = await (await unzip(viewerScript)).text();
    document.head.appendChild(script);
    viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
    for (const command of commands) {{
        const buffer = await (await unzip(command)).arrayBuffer();
        viewer.handle_command_bytearray(new Uint8Array(buffer));
    }}
}})();
</script>
</body>
</html>
"""


def _zipped(data: bytes) -> str:
    return base64.b64encode(gzip.compress(data, compresslevel=9, mtime=0)).decode("ascii")


def _compressed_page(html: str) -> str:
    """meshcat's static HTML as :data:`_PAGE`: its script and its commands gzipped (a
    meshcat that writes its page otherwise gets its page back as it is)."""
    script, commands = _VIEWER_JS.search(html), _COMMAND.findall(html)
    if script is None or "MeshCat" not in script.group(1) or not commands:
        return html
    return _PAGE.format(script=_zipped(script.group(1).encode("utf-8")),
                        commands="".join(f'"{_zipped(base64.b64decode(c))}",\n'
                                         for c in commands))


def _scene(source, xs, dt, markers) -> _Scene:
    """Check the arguments of :func:`show` and :func:`export_html`."""
    if isinstance(source, ShootingProblem):
        info = problem_info(source)
        if info.robot_model is not None:
            model, visual_model = info.robot_model, info.visual_model
        elif isinstance(source.terminal_model, CartPoleModel):
            model, visual_model = cartpole_models()
        else:
            raise ValueError("problem_or_models: this problem carries no robot_model to "
                             "draw; pass (robot_model, visual_model)")
        dt = time_step(source) if dt is None else dt
        markers = _problem_markers(source) if markers is None else markers
    elif isinstance(source, tuple) and len(source) == 2:
        model, visual_model = source
    else:
        raise ValueError("problem_or_models: expected a ShootingProblem or "
                         f"(robot_model, visual_model), got {type(source).__name__}")
    if not isinstance(model, pin.Model):
        raise ValueError(f"robot_model: expected a pin.Model, got {type(model).__name__}")
    if not isinstance(visual_model, pin.GeometryModel):
        raise ValueError("visual_model: expected a pin.GeometryModel to draw, got "
                         f"{type(visual_model).__name__}")
    if dt is None:
        raise ValueError("dt: expected the time step between states, got None")
    return _Scene(model, visual_model, _configurations(model, xs), as_dt(dt),
                  [_marker(m, i) for i, m in enumerate(() if markers is None else markers)])


def _problem_markers(problem: ShootingProblem) -> list:
    """The references of the terminal node's active frame costs: placements and positions."""
    costs = getattr(getattr(problem.terminal_model, "differential", None), "costs", None)
    terms = [] if costs is None else [term.residual for term in costs.terms.values()
                                      if term.active]
    return [pin.SE3(r.M_ref) if isinstance(r, ResidualFramePlacement) else np.array(r.p_ref)
            for r in terms if isinstance(r, (ResidualFramePlacement, ResidualFrameTranslation))]


def _configurations(model: pin.Model, xs) -> np.ndarray:
    """The configurations (T, nq) of the states or configurations ``xs``."""
    try:
        qs = np.asarray(xs, dtype=float)
    except (TypeError, ValueError):
        raise ValueError("xs: expected an array of states") from None
    widths = (model.nq, model.nq + model.nv)
    if qs.ndim != 2 or len(qs) == 0 or qs.shape[1] not in widths:
        raise ValueError(f"xs: expected states (T, {widths[1]}) or configurations "
                         f"(T, {widths[0]}) of the robot model, got shape {qs.shape}")
    if not np.all(np.isfinite(qs)):
        raise ValueError("xs: contains NaN or inf")
    return qs[:, :model.nq]


def _marker(marker, i: int) -> tuple[pin.SE3, bool]:
    """(placement, is a frame) of a marker: a pin.SE3, or a position (3,)."""
    if isinstance(marker, pin.SE3):
        return marker, True
    position = np.asarray(marker, dtype=float)
    if position.shape != (3,) or not np.all(np.isfinite(position)):
        raise ValueError(f"markers[{i}]: expected a position (3,) or a pin.SE3, "
                         f"got {marker!r}")
    return pin.SE3(np.eye(3), position), False


def _draw(viewer, scene: _Scene) -> MeshcatVisualizer:
    """Load the robot and the markers into the meshcat ``viewer``, aim the camera and set
    the animation; returns Pinocchio's visualizer at the first configuration."""
    import meshcat.geometry as mg
    from meshcat.animation import Animation
    from pinocchio.visualize import MeshcatVisualizer

    viz = MeshcatVisualizer(scene.model, None, scene.visual_model)
    viz.initViewer(viewer=viewer)
    viz.loadViewerModel()
    for i, (placement, is_frame) in enumerate(scene.markers):
        node = viewer[f"markers/{i}"]
        node.set_transform(placement.homogeneous)
        node["sphere"].set_object(mg.Sphere(0.03),
                                  mg.MeshLambertMaterial(color=0xFF0000, opacity=0.8))
        if is_frame:
            node["frame"].set_object(mg.triad(0.3))
    _aim_camera(viewer, scene)
    animation = Animation(default_framerate=1.0 / scene.dt)
    try:
        for i, q in enumerate(scene.qs):
            with animation.at_frame(viewer, i) as frame:
                viz.viewer = frame  # display() writes frame i instead of the scene
                viz.display(q)
    finally:
        viz.viewer = viewer
    viz.display(scene.qs[0])
    # Looped: played once, a heavy scene may show the pose before the animation instead.
    viewer.set_animation(animation, repetitions=float("inf"))
    return viz


def _aim_camera(viewer, scene: _Scene) -> None:
    """Place the camera, which looks at the origin, to see the robot's frames and centres of
    mass over the trajectory and the markers, across their narrower side, from above."""
    model, data = scene.model, scene.model.createData()
    points = [placement.translation for placement, _ in scene.markers]
    for q in scene.qs:
        pin.framesForwardKinematics(model, data, q)
        points.extend(np.array(oMf.translation) for oMf in data.oMf)
        points.extend(oMi.act(inertia.lever) for oMi, inertia in zip(data.oMi, model.inertias))
    extent = np.ptp(points, axis=0)
    side = np.array([1.0, 0.0, 0.4] if extent[0] < extent[1] else [0.0, -1.0, 0.4])
    reach = max(np.max(np.linalg.norm(points, axis=1)), 1.0)
    eye = 1.8 * reach * side / np.linalg.norm(side)  # sees a ball of radius reach
    # the camera's node is y-up: a world position (x, y, z) is (x, z, -y) there
    viewer["/Cameras/default/rotated/<object>"].set_property("position",
                                                             [eye[0], eye[2], -eye[1]])
