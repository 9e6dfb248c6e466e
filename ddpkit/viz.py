"""Display in meshcat: a trajectory of a Pinocchio model animated in the browser.

meshcat and Pinocchio's visualizers are imported only when a function here is called.
The meshcat server is started once per process, bound to 127.0.0.1 only (meshcat 0.3's
own ``meshcat.Visualizer()`` binds its web server to every interface), and stopped when
the process exits.
"""

from __future__ import annotations

import atexit
import contextlib
import io
import subprocess
import sys
from typing import Sequence

import numpy as np
import pinocchio as pin

#: Started in a subprocess: meshcat's server with its web server bound to 127.0.0.1 (its
#: ZeroMQ socket is already local; the web server's ``listen`` has no address by default).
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


def _start_server() -> tuple[str, str]:
    """(zmq_url, web_url) of this process's local meshcat server, started on first use."""
    if _server:
        return _server["zmq_url"], _server["web_url"]
    proc = subprocess.Popen([sys.executable, "-u", "-c", _SERVER], stdout=subprocess.PIPE,
                            stderr=subprocess.DEVNULL, start_new_session=True, text=True)
    atexit.register(_stop_server, proc)
    urls = {}
    while len(urls) < 2:
        line = proc.stdout.readline()
        if not line:
            raise RuntimeError(f"the meshcat server exited with code {proc.wait()}")
        key, _, value = line.strip().partition("=")
        if key in ("zmq_url", "web_url"):
            urls[key] = value
    _server.update(urls, proc=proc)
    return urls["zmq_url"], urls["web_url"]


def _stop_server(proc: subprocess.Popen) -> None:
    proc.terminate()
    try:
        proc.wait(timeout=5)
    except subprocess.TimeoutExpired:
        proc.kill()


def show_trajectory(robot_model: pin.Model, visual_model: pin.GeometryModel, xs, dt: float,
                    markers: Sequence[Sequence[float]] | None = None):
    """Animate the states ``xs`` (each starts with the nq coordinates of a configuration of
    ``robot_model``) in meshcat, one state every ``dt`` seconds, and print the viewer's URL.

    ``markers``: world positions (3,) drawn as small spheres (targets, waypoints).
    Returns Pinocchio's ``MeshcatVisualizer``: ``viz.play(qs, dt)`` replays, and the server
    lives until this process exits.
    """
    import meshcat
    import meshcat.geometry as mg
    import meshcat.transformations as mt
    from pinocchio.visualize import MeshcatVisualizer

    zmq_url, web_url = _start_server()
    with contextlib.redirect_stdout(io.StringIO()):  # meshcat prints the URL too
        viewer = meshcat.Visualizer(zmq_url=zmq_url)
    for node in ("pinocchio", "markers"):  # one trajectory per scene
        viewer[node].delete()
    viz = MeshcatVisualizer(robot_model, None, visual_model)
    viz.initViewer(viewer=viewer)
    viz.loadViewerModel()
    for i, position in enumerate(markers or ()):
        node = viz.viewer[f"markers/{i}"]
        node.set_object(mg.Sphere(0.02), mg.MeshLambertMaterial(color=0xFF0000, opacity=0.8))
        node.set_transform(mt.translation_matrix(np.asarray(position, dtype=float)))
    print(f"meshcat: open {web_url}")
    qs = np.asarray(xs, dtype=float)[:, :robot_model.nq]
    viz.play(qs, dt)
    return viz
