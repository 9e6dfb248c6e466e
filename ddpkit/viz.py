"""Display in meshcat: a robot's trajectory, animated in a loop live in the browser
(:func:`show`) or in a standalone HTML file that opens offline (:func:`export_html`).

Both take a ddpkit problem (drawn from its ``problem.info``, with the goals of its terminal
frame costs as markers; the analytic cart-pole is drawn with :func:`cartpole_models`) or a
pair ``(robot_model, visual_model)``. meshcat is imported only when called. The live
server runs in a subprocess with every socket bound to 127.0.0.1 (meshcat 0.3 binds its
web server to every interface) until :func:`stop_server` or the end of the process.

Legged problems: given the controls ``us`` too, each node's contact forces
(:func:`contact_forces`) are drawn as arrows at the feet, and the swinging feet's targets
(:func:`foot_targets`) as markers: discs where they touch down, dots along the swing.
"""

from __future__ import annotations

import atexit
import base64
import contextlib
import functools
import gzip
import io
import re
import subprocess
import sys
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace
from typing import TYPE_CHECKING, NamedTuple, Sequence

import numpy as np
import pinocchio as pin

from ddpkit.analytic import CartPoleModel
from ddpkit.costs import ResidualFramePlacement, ResidualFrameTranslation
from ddpkit.models import CARTPOLE_URDF
from ddpkit.multibody import ContactFwdDynamics, ImpulseFwdDynamics, IntegratedActionModel
from ddpkit.problem import ShootingProblem
from ddpkit._checks import as_dt, as_number, as_vector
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

#: Colours of the contact forces, the impulses, the touch-down targets and the swing targets.
FORCE_COLOR, IMPULSE_COLOR, FOOTSTEP_COLOR, SWING_COLOR = 0x1F77B4, 0xFF7F0E, 0x2CA02C, 0x98DF8A
#: An arrow's shaft radius, its head's radius and length (m).
ARROW_RADIUS, HEAD_RADIUS, HEAD_LENGTH = 0.012, 0.03, 0.05


class FootTarget(NamedTuple):
    """A swinging foot's target: at node ``node`` (N: the terminal node) the frame
    ``frame`` (a name) should be at ``position`` (3,), world frame; ``touchdown`` when the
    node is the foot's touch-down (an impulse node), else a point of its swing."""

    node: int
    frame: str
    position: np.ndarray
    touchdown: bool


@dataclass
class _Scene:
    """What a display draws; a marker is (placement, drawn as a frame too). ``arrows``: per
    state, {name: (origin, vector (m), is an impulse)}; ``footsteps``: (position,
    touch-down) of the foot targets."""

    model: pin.Model
    visual_model: pin.GeometryModel
    qs: np.ndarray
    dt: float
    markers: list[tuple[pin.SE3, bool]]
    arrows: list[dict[str, tuple[np.ndarray, np.ndarray, bool]]] = field(default_factory=list)
    footsteps: list[tuple[np.ndarray, bool]] = field(default_factory=list)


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


def show(problem_or_models, xs, dt: float | None = None, markers: Sequence | None = None,
         *, us=None, forces: Sequence | None = None,
         force_scale: float | None = None) -> MeshcatVisualizer:
    """Animate ``xs`` in this process's local meshcat server at one state per ``dt``
    seconds, in a loop (the viewer's Animations panel pauses and scrubs it), and print
    the viewer's URL.

    ``problem_or_models``: a ddpkit problem or ``(robot_model, visual_model)``. ``xs``:
    states (T, nq + nv) or configurations (T, nq). ``dt``: default the problem's time
    step. ``markers``: world positions (3,) drawn as red spheres and ``pin.SE3``
    placements drawn as frames; default the goals of the problem's terminal frame costs.
    A problem's foot targets (:func:`foot_targets`) are drawn too: green discs where a
    foot touches down, small dots along its swing.

    Contact forces, drawn as arrows from each contact frame along the force: ``us``, the
    controls of the problem's trajectory (an (N, nu) array or one vector per node), draws
    each node's forces at (xs, us) (:func:`contact_forces`, which evaluates the problem
    there) at the node's state, blue, and an impulse node's impulse p as the force p / dt
    over one time step, orange; a foot out of contact has no arrow. Or ``forces``: one
    {name: (position (3,), force (3,))} per state (T or T - 1 of them), world frame, drawn
    blue. ``force_scale``: metres of arrow per newton; default: the robot's weight m g is
    as long as its CoM is high above the lowest contact at the first state with forces
    (at least 0.1 m), so that four feet sharing the weight draw four quarter-height arrows.

    Returns Pinocchio's ``MeshcatVisualizer`` on the server's scene.
    """
    scene = _scene(problem_or_models, xs, dt, markers, us, forces, force_scale)
    zmq_url, web_url = _start_server()
    with contextlib.redirect_stdout(io.StringIO()):  # meshcat prints the URL too
        viewer = _meshcat().Visualizer(zmq_url=zmq_url)
    viewer.window.send = functools.partial(_send_live, viewer.window)
    for node in ("pinocchio", "markers", "forces", "impulses", "footsteps"):
        viewer[node].delete()  # one trajectory per scene
    viz = _draw(viewer, scene)
    print(f"meshcat: open {web_url}")
    return viz


def export_html(problem_or_models, xs, path: str | Path, dt: float | None = None,
                markers: Sequence | None = None, *, us=None, forces: Sequence | None = None,
                force_scale: float | None = None) -> Path:
    """Write the animation of :func:`show` (same arguments) to ``path`` as one HTML file
    that a browser opens offline: the viewer's JavaScript and every mesh are inlined.
    Starts no server; returns the path."""
    # Meshes are sent once (the animation only moves them), their Collada coordinates
    # rounded (_ROUNDING: a fraction of a pixel), and the viewer's script and each of
    # meshcat's commands gzipped, unzipped by the browser (DecompressionStream: Chrome 80,
    # Firefox 113, Safari 16.4): the Panda reaching animation takes 2.9 MB instead of 15.
    scene = _scene(problem_or_models, xs, dt, markers, us, forces, force_scale)
    window = _OfflineWindow()
    _draw(_meshcat().Visualizer(window=window), scene)
    Path(path).write_text(window.page(), encoding="utf-8")
    return Path(path)


def contact_forces(problem: ShootingProblem, xs, us) -> list[dict[str, tuple]]:
    """The contact forces of each running node of ``problem`` at (xs, us): N dicts
    {frame name: (position (3,), force (3,))}, the contact frame's world position at the
    node's state and the linear force it receives, world frame (a 6D contact's force
    without its moment). An impulse node gives its impulses (N s) instead; a node without
    contacts, an empty dict.

    Evaluates the problem at (xs, us) (``problem.calc``, which overwrites the problem's
    last evaluation) and reads each contact node's force stack ``f`` (n, nc) (the
    integrated model's ``stack.differential.f``, an impulse model's ``stack.f``) through
    its contact set's slices: a LOCAL_WORLD_ALIGNED force is world-aligned already, a
    LOCAL one is turned by the frame's world rotation, ``oMf.R f``.
    """
    if not isinstance(problem, ShootingProblem):
        raise ValueError(f"problem: expected a ShootingProblem, got {type(problem).__name__}")
    xs = problem.check_xs(xs)
    problem.calc(xs, us)
    model = problem.state.pin_model
    data = model.createData()
    forces: list[dict[str, tuple]] = []
    for run_model, start, stop, stack in problem.runs:
        run = _contact_run(run_model, stack)
        for i in range(stop - start):
            node: dict[str, tuple] = {}
            if run is not None:
                frames, f = run
                pin.framesForwardKinematics(model, data, xs[start + i, :model.nq])
                for frame_id, rows, local in frames:
                    oMf = data.oMf[frame_id]
                    linear = f[i, rows][:3]
                    node[model.frames[frame_id].name] = (
                        np.array(oMf.translation), oMf.rotation @ linear if local
                        else np.array(linear))
            forces.append(node)
    return forces


def foot_targets(problem: ShootingProblem) -> list[FootTarget]:
    """The targets of the swinging feet of a legged ``problem``: the nodes' references
    (:meth:`ShootingProblem.reference`) of the active frame-translation and
    frame-placement costs of its contact nodes on frames that are not in contact there (a
    swing), and of its impulse nodes (a touch-down when the frame lands there). Nodes without contacts give none (a Panda's hand target is
    not a foot's). The terminal node is node N."""
    targets = []
    models = list(problem.running_models) + [problem.terminal_model]
    for k, model in enumerate(models):
        found = _contact_model(model)
        if found is None:
            continue
        contacts, costs, impulse = found
        if costs is None:
            continue
        in_contact = {frame_id for frame_id, _, _ in _contact_frames(contacts)}
        for term in (t for t in costs.terms.values() if t.active):
            r = term.residual
            if not isinstance(r, (ResidualFramePlacement, ResidualFrameTranslation)):
                continue
            reference = problem.reference(k, term.name)  # the node's own
            position = np.array(reference.translation if isinstance(r, ResidualFramePlacement)
                                else reference)
            touchdown = impulse and r.frame_id in in_contact
            if touchdown or r.frame_id not in in_contact:
                targets.append(FootTarget(k, r.frame_name, position, touchdown))
    return targets


def _contact_model(model) -> tuple | None:
    """(contact set, cost sum, is an impulse node) of a contact node's model (an
    integrated ContactFwdDynamics) or an impulse node's, or None for another node."""
    if isinstance(model, ImpulseFwdDynamics):
        return model.contacts, model.costs, True
    differential = getattr(model, "differential", None)
    if isinstance(model, IntegratedActionModel) and isinstance(differential,
                                                              ContactFwdDynamics):
        return differential.contacts, differential.costs, False
    return None


def _contact_run(model, stack) -> tuple | None:
    """(frames, f) of a run of contact nodes: :func:`_contact_frames` of its contact set
    and its force stack (n, nc); None for nodes without contacts."""
    found = _contact_model(model)
    if found is None:
        return None
    contacts, _, impulse = found
    f = stack.f if impulse else stack.differential.f
    return _contact_frames(contacts), f


def _contact_frames(contacts) -> list[tuple[int, slice, bool]]:
    """(frame id, slice into the stacked forces, force in the LOCAL frame) of each active
    contact of a contact set."""
    slices, _ = contacts.layout()
    return [(contact.frame_id, slices[contact.frame_id], contact.reference_frame == pin.LOCAL)
            for _, contact in contacts.active()]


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


def _lowered(command, compact: bool = False, done: dict | None = None) -> dict:
    """A meshcat command as the data sent, its Collada meshes made drawable
    (:func:`_uniform_dae`) and, if ``compact``, smaller (:func:`_compact_dae`); ``done``
    keeps the meshes made, by their text (a robot's legs share theirs)."""
    data = command.lower()
    mesh = data.get("object", {}).get("object", {}) if data["type"] == "set_object" else {}
    if mesh.get("type") == "_meshfile_object" and mesh.get("format") == "dae":
        text = mesh["data"]
        made = None if done is None else done.get(text)
        if made is None:
            made = _uniform_dae(text)
            made = _compact_dae(made) if compact else made
            if done is not None:
                done[text] = made
        mesh["data"] = made
    return data


def _send_live(window, command) -> None:
    """meshcat's ``ViewerWindow.send`` (to the server), of the command as :func:`_lowered`."""
    import umsgpack

    data = _lowered(command)
    window.zmq_socket.send_multipart([data["type"].encode("utf-8"),
                                      data["path"].encode("utf-8"), umsgpack.packb(data)])
    window.zmq_socket.recv()


class _OfflineWindow:
    """A meshcat window that runs the server's handler (``ZMQWebSocketBridge.handle_zmq``)
    in process: it keeps the scene as the server would, and writes it as :data:`_PAGE`."""

    def __init__(self) -> None:
        from meshcat.servers.tree import SceneTree

        self.tree = SceneTree()
        self._replies: list[bytes] = []
        self._meshes: dict[str, str] = {}
        self.zmq_socket = SimpleNamespace(send=self._replies.append)

    def send(self, command) -> None:
        import umsgpack

        data = _lowered(command, compact=True, done=self._meshes)
        self._handle([data["type"].encode(), data["path"].encode(), umsgpack.packb(data)])

    def page(self) -> str:
        """The scene as :data:`_PAGE`: meshcat's viewer script and the scene's commands in
        the order of the server's own static page (its walk of the scene tree), each
        gzipped. (The server's page, which inlines them in base64 by repeated string
        concatenation, took 3 s of ANYmal's 7.)"""
        from meshcat.servers.tree import walk
        from meshcat.servers.zmqserver import VIEWER_ROOT

        commands = []
        for node in walk(self.tree):
            commands += [node.object] if node.object is not None else []
            commands += node.properties
            commands += [node.transform] if node.transform is not None else []
            commands += [node.animation] if node.animation is not None else []
        script = (Path(VIEWER_ROOT) / "main.min.js").read_bytes()
        return _PAGE.format(script=_zipped(script),
                            commands="".join(f'"{_zipped(c)}",\n' for c in commands))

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


_MESH = re.compile(r"<mesh>.*?</mesh>", re.S)
_PRIMITIVE = re.compile(r"(<(triangles|polylist|polygons|lines|linestrips|trifans|tristrips)"
                        r"\b[^>]*>)(.*?</\2>)", re.S)
_INPUT = re.compile(r'<input\b[^>]*semantic="(\w+)"[^>]*>')


def _uniform_dae(text: str) -> str:
    """A Collada file whose meshes all have texture coordinates if one has: meshcat's
    viewer merges a file's meshes into one geometry, which fails if only some have them
    (ANYmal's trunk), and then draws nothing of the file, and in an exported page, nothing
    after it. A mesh without them gets zeros, one pair per vertex, indexed as its
    vertices (the same ``offset``)."""
    if 'semantic="TEXCOORD"' not in text:
        return text
    count = 0

    def complete(match: re.Match) -> str:
        nonlocal count
        mesh = match.group(0)
        if all('semantic="TEXCOORD"' in p.group(3) for p in _PRIMITIVE.finditer(mesh)):
            return mesh
        position = re.search(r'<vertices\b.*?semantic="POSITION"[^>]*source="#([^"]+)"', mesh,
                             re.S)
        accessor = position and re.search(
            rf'<source\b[^>]*id="{re.escape(position.group(1))}".*?<accessor\b[^>]*'
            r'count="(\d+)"', mesh, re.S)
        if accessor is None:
            return mesh  # not a layout this knows: left as it is
        n, uv = int(accessor.group(1)), f"ddpkit-uv-{count}"
        count += 1
        source = (f'<source id="{uv}"><float_array id="{uv}-array" count="{2 * n}">'
                  + " ".join(["0"] * (2 * n)) + f'</float_array><technique_common><accessor '
                  f'source="#{uv}-array" count="{n}" stride="2"><param name="S" type="float"/>'
                  '<param name="T" type="float"/></accessor></technique_common></source>')

        def add_input(p: re.Match) -> str:
            head, _, body = p.groups()
            if 'semantic="TEXCOORD"' in body:
                return p.group(0)
            vertex = re.search(r'<input\b[^>]*semantic="VERTEX"[^>]*offset="(\d+)"', body)
            offset = vertex.group(1) if vertex else "0"
            return (f'{head}<input semantic="TEXCOORD" source="#{uv}" offset="{offset}" '
                    f'set="0"/>{body}')

        mesh = _PRIMITIVE.sub(add_input, mesh)
        return mesh.replace("<vertices", source + "<vertices", 1)

    return _MESH.sub(complete, text)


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
    """``data`` gzipped, in base64. Level 5: 1% larger than level 9 (the Panda's page
    2.94 MB) in a fifth of the time (ANYmal's 26 MB of commands in 1.5 s)."""
    return base64.b64encode(gzip.compress(data, compresslevel=5, mtime=0)).decode("ascii")


def _scene(source, xs, dt, markers, us=None, forces=None, force_scale=None) -> _Scene:
    """Check the arguments of :func:`show` and :func:`export_html`."""
    problem = source if isinstance(source, ShootingProblem) else None
    if problem is not None:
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
    if force_scale is not None:
        force_scale = as_number(force_scale, "force_scale")
    qs = _configurations(model, xs)
    dt = as_dt(dt)
    marks = [_marker(m, i) for i, m in enumerate(() if markers is None else markers)]
    if us is not None and forces is not None:
        raise ValueError("us, forces: give one of them (us computes the forces)")
    if us is not None:
        if problem is None:
            raise ValueError("us: the forces at (xs, us) are those of a problem's nodes; "
                             "with (robot_model, visual_model) pass forces= instead")
        impulses = {k for k, m in enumerate(problem.running_models)
                    if isinstance(m, ImpulseFwdDynamics)}
        nodes = contact_forces(problem, xs, us)
        arrows = [{name: (p, f / dt if k in impulses else f, k in impulses)
                   for name, (p, f) in node.items()} for k, node in enumerate(nodes)]
    else:
        arrows = [{name: (p, f, False) for name, (p, f) in node.items()}
                  for node in _check_forces(forces, len(qs))]
    if arrows and force_scale is None:
        force_scale = _weight_scale(model, qs, arrows)
    arrows = [{name: (p, force_scale * f, impulse) for name, (p, f, impulse) in node.items()}
              for node in arrows]
    footsteps = ([] if problem is None else
                 [(target.position, target.touchdown) for target in foot_targets(problem)])
    return _Scene(model, visual_model, qs, dt, marks, arrows, footsteps)


def _check_forces(forces, count: int) -> list[dict[str, tuple]]:
    """``forces``: None (none), or count or count - 1 dicts {name: (position, force)}."""
    if forces is None:
        return []
    try:
        nodes = list(forces)
    except TypeError:
        raise ValueError("forces: expected one dict {name: (position, force)} per state") \
            from None
    if len(nodes) not in (count, count - 1):
        raise ValueError(f"forces: expected {count} or {count - 1} dicts (one per state or "
                         f"per running node), got {len(nodes)}")
    checked = []
    for k, node in enumerate(nodes):
        if not isinstance(node, dict):
            raise ValueError(f"forces[{k}]: expected a dict {{name: (position, force)}}, "
                             f"got {type(node).__name__}")
        entries = {}
        for name, value in node.items():
            try:
                position, force = value
            except (TypeError, ValueError):
                raise ValueError(f"forces[{k}][{name!r}]: expected (position, force), got "
                                 f"{value!r}") from None
            entries[str(name)] = (as_vector(position, 3, f"forces[{k}][{name!r}] position"),
                                  as_vector(force, 3, f"forces[{k}][{name!r}] force"))
        checked.append(entries)
    return checked


def _weight_scale(model: pin.Model, qs: np.ndarray, arrows: list[dict]) -> float:
    """Metres per newton such that the robot's weight is as long as its CoM is high above
    the lowest arrow at the first state with arrows (at least 0.1 m); 1 mm per newton
    without gravity."""
    weight = pin.computeTotalMass(model) * np.linalg.norm(model.gravity.linear)
    k = next((k for k, node in enumerate(arrows) if node), None)
    if k is None or weight <= 0.0:
        return 1e-3
    com = pin.centerOfMass(model, model.createData(), qs[k])
    ground = min(p[2] for p, _, _ in arrows[k].values())
    return max(com[2] - ground, 0.1) / weight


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
    _draw_footsteps(viewer, scene.footsteps)
    arrows = _load_arrows(viewer, scene.arrows)
    _aim_camera(viewer, scene)
    animation = Animation(default_framerate=1.0 / scene.dt)
    try:
        for i, q in enumerate(scene.qs):
            with animation.at_frame(viewer, i) as frame:
                viz.viewer = frame  # display() writes frame i instead of the scene
                viz.display(q)
                _place_arrows(frame, arrows, scene.arrows, i)
    finally:
        viz.viewer = viewer
    viz.display(scene.qs[0])
    _place_arrows(viewer, arrows, scene.arrows, 0)
    # Looped: played once, a heavy scene may show the pose before the animation instead.
    viewer.set_animation(animation, repetitions=float("inf"))
    return viz


def _draw_footsteps(viewer, footsteps: list[tuple[np.ndarray, bool]]) -> None:
    """Touch-down targets as flat discs (radius 4 cm), swing targets as dots (8 mm)."""
    import meshcat.geometry as mg

    disc = mg.Cylinder(0.004, 0.04)  # meshcat's cylinders stand along y: turned to z
    upright = np.eye(4)
    upright[:3, :3] = pin.utils.rotate("x", np.pi / 2)
    for i, (position, touchdown) in enumerate(footsteps):
        node = viewer[f"footsteps/{i}"]
        placement = upright.copy() if touchdown else np.eye(4)
        placement[:3, 3] = position
        node.set_transform(placement)
        if touchdown:
            node.set_object(disc, mg.MeshLambertMaterial(color=FOOTSTEP_COLOR, opacity=0.9))
        else:
            node.set_object(mg.Sphere(0.008), mg.MeshLambertMaterial(color=SWING_COLOR))


def _load_arrows(viewer, arrows: list[dict]) -> list[tuple[str, bool, str]]:
    """Load one arrow per name and kind of ``arrows`` (a unit shaft and a head along y,
    hidden until placed); returns (name, is an impulse, meshcat path) of each."""
    import meshcat.geometry as mg

    kinds = sorted({(name, impulse) for node in arrows
                    for name, (_, _, impulse) in node.items()})
    loaded = []
    for name, impulse in kinds:
        path = f"{'impulses' if impulse else 'forces'}/{name}"
        material = mg.MeshLambertMaterial(color=IMPULSE_COLOR if impulse else FORCE_COLOR)
        viewer[path]["shaft"].set_object(mg.Cylinder(1.0, ARROW_RADIUS), material)
        viewer[path]["head"].set_object(
            mg.Cylinder(HEAD_LENGTH, radiusTop=0.0, radiusBottom=HEAD_RADIUS), material)
        loaded.append((name, impulse, path))
    return loaded


def _place_arrows(target, loaded: list[tuple[str, bool, str]], arrows: list[dict],
                  i: int) -> None:
    """Show the arrows of state i in ``target`` (the scene, or an animation frame): each
    from its origin along its vector, with the head at the tip; hide the others."""
    node = arrows[i] if i < len(arrows) else {}
    for name, impulse, path in loaded:
        arrow = node.get(name)
        length = 0.0 if arrow is None or arrow[2] != impulse else np.linalg.norm(arrow[1])
        _set(target[path], "visible", "boolean", bool(length > 0.0))
        if length == 0.0:
            continue
        origin, vector, _ = arrow
        placement = np.eye(4)
        placement[:3, :3] = pin.Quaternion.FromTwoVectors(np.array([0.0, 1.0, 0.0]),
                                                          vector / length).matrix()
        placement[:3, 3] = origin
        target[path].set_transform(placement)
        head = min(HEAD_LENGTH, length)  # a short arrow is all head, shortened
        shaft = length - head
        _set(target[path]["shaft"], "position", "vector3", [0.0, shaft / 2, 0.0])
        _set(target[path]["shaft"], "scale", "vector3", [1.0, max(shaft, 1e-6), 1.0])
        _set(target[path]["head"], "position", "vector3", [0.0, shaft + head / 2, 0.0])
        _set(target[path]["head"], "scale", "vector3", [1.0, head / HEAD_LENGTH, 1.0])


def _set(target, prop: str, jstype: str, value) -> None:
    """Set a property of a scene node (meshcat's Visualizer) or of an animation frame."""
    if hasattr(target, "current_frame"):
        target.set_property(prop, jstype, value)
    else:
        target.set_property(prop, value)


def _aim_camera(viewer, scene: _Scene) -> None:
    """Place the camera, which looks at the origin, to see the robot's frames and centres of
    mass over the trajectory and the markers, across their narrower side, from above."""
    model, data = scene.model, scene.model.createData()
    points = [placement.translation for placement, _ in scene.markers]
    points += [position for position, _ in scene.footsteps]
    points += [p + v for node in scene.arrows for p, v, _ in node.values()]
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
