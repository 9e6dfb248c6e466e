"""The meshcat display: an exported HTML file draws the robot in a real browser with the
network cut off, loads nothing from the network, and the live server listens on
127.0.0.1 only and stops.

The browser test runs headless Chromium (Debian's ``apt-get install -y chromium``) on the
exported HTML of a trajectory and on the same scene without the robot, and counts the
pixels that differ where the robot stands.
"""

from __future__ import annotations

import base64
import gzip
import hashlib
import json
import os
import re
import shutil
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import ddpkit as dk
from ddpkit import viz

CHROMIUM = shutil.which("chromium")
NODE = shutil.which("node")
needs_chromium = pytest.mark.skipif(
    CHROMIUM is None, reason="no chromium binary on PATH (Debian: apt-get install -y chromium)")
#: Headless, no GPU, no background traffic, and every host name unresolvable: a page that
#: needed the network would not draw.
CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                  "--no-first-run", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync", "--window-size=800,600",
                  "--virtual-time-budget=1000", "--host-resolver-rules=MAP * ~NOTFOUND"]
#: URLs that are XML namespace names (identifiers, never fetched).
NAMESPACES = {"http://www.w3.org/1999/xhtml", "http://www.collada.org/2005/11/COLLADASchema"}
URL = re.compile(rb"https?://[^\s\"'<>()\\]*")


@pytest.fixture(scope="module")
def cartpole():
    """The analytic cart-pole swing-up and its solution's states."""
    problem = dk.problems.cartpole_swingup()
    return problem, dk.FDDP(problem).solve().xs


@pytest.fixture(scope="module")
def panda():
    """A short Panda reaching problem and its solution's states."""
    problem = dk.problems.panda_reaching(N=20, dt=0.05)
    result = dk.FDDP(problem).solve([problem.x0] * 21, problem.initial_us(), maxiter=50)
    return problem, result.xs


@pytest.fixture(scope="module")
def panda_html(panda, tmp_path_factory):
    return viz.export_html(*panda, tmp_path_factory.mktemp("html") / "panda.html")


def _screenshot(html: Path) -> np.ndarray:
    """The RGB pixels (600, 800, 3) of headless Chromium's view of ``html``."""
    png = html.with_suffix(".png")
    profile = html.parent / f"{html.stem}-profile"
    subprocess.run([CHROMIUM, *CHROMIUM_FLAGS, f"--user-data-dir={profile}",
                    f"--screenshot={png}", html.as_uri()],
                   check=True, capture_output=True, timeout=60)
    from PIL import Image

    return np.asarray(Image.open(png).convert("RGB"), dtype=int)


def _robot_pixels(html: Path, empty_html: Path) -> int:
    """How many pixels differ between the two views in the middle 400 x 400 of the image,
    where the robot stands (the camera looks at the world's origin)."""
    with_robot, without = _screenshot(html), _screenshot(empty_html)
    differ = np.abs(with_robot - without).max(axis=2) > 40
    return int(differ[100:500, 200:600].sum())


@needs_chromium
def test_browser_draws_the_cartpole(cartpole, tmp_path):
    problem, xs = cartpole
    html = viz.export_html(problem, xs, tmp_path / "cartpole.html")
    empty = viz.export_html((viz.cartpole_models()[0], pin.GeometryModel()), xs,
                            tmp_path / "empty.html", dt=viz.time_step(problem))
    assert _robot_pixels(html, empty) > 1500


@needs_chromium
def test_browser_draws_the_panda(panda, panda_html, tmp_path):
    problem, xs = panda
    info = problem.info
    empty = viz.export_html((info.robot_model, pin.GeometryModel()), xs,
                            tmp_path / "empty.html", dt=info.dt, markers=[info.target])
    assert _robot_pixels(panda_html, empty) > 1500


def _blobs(html: bytes) -> list[bytes]:
    """The gzipped data of the page, unzipped: the viewer's script, then each command."""
    return [gzip.decompress(base64.b64decode(blob))
            for blob in re.findall(rb'"([A-Za-z0-9+/]{40,}=*)"', html)]


def test_html_loads_nothing_from_the_network(panda_html):
    html = panda_html.read_bytes()
    assert not re.search(rb"<(script|link|img|iframe)[^>]*(src|href)\s*=", html, re.I)
    blobs = _blobs(html)
    assert b"MeshCat" in blobs[0] and len(blobs) > 10  # the viewer, the meshes, the animation
    urls = {url.decode() for text in [html, *blobs] for url in URL.findall(text)}
    assert urls <= NAMESPACES


def test_panda_reaching_html_is_under_3_mb(tmp_path):
    """The full reference problem's animation (101 frames, 11 meshes): 15 MB before the
    meshes were rounded and the page gzipped."""
    problem = dk.problems.panda_reaching()
    xs = np.tile(problem.x0, (problem.N + 1, 1))
    xs[:, :7] += np.linspace(0.0, 0.5, problem.N + 1)[:, None]  # a moving arm
    html = viz.export_html(problem, xs, tmp_path / "panda.html")
    assert html.stat().st_size < 3e6
    blobs = _blobs(html.read_bytes())
    meshes = [blob for blob in blobs if b"<COLLADA" in blob]
    assert len(meshes) == len(problem.info.visual_model.geometryObjects)


def test_compact_dae_rounds_only_positions_and_normals():
    text = ('<mesh>\n  <float_array id="a-mesh-positions-array" count="3">0.12345678 '
            '-0.00001 1</float_array>\n  <float_array id="a-mesh-normals-array" count="3">'
            '0.577 -0.5773503 0.005</float_array>\n  <float_array id="a-mesh-map-0-array" '
            'count="2">0.123456 0.5</float_array></mesh>')
    assert viz._compact_dae(text) == (
        '<mesh><float_array id="a-mesh-positions-array" count="3">0.1235 0 1</float_array>'
        '<float_array id="a-mesh-normals-array" count="3">0.58 -0.58 0</float_array>'
        '<float_array id="a-mesh-map-0-array" count="2">0.123456 0.5</float_array></mesh>')


@pytest.mark.skipif(NODE is None, reason="no node binary on PATH")
def test_page_script_hands_meshcat_every_command_in_order(cartpole, tmp_path):
    """The page's own script, run by node with a stand-in for meshcat's viewer: it unzips
    the viewer's script and then each command, exactly, in the order of the file."""
    problem, xs = cartpole
    html = viz.export_html(problem, xs[::10], tmp_path / "cartpole.html").read_text()
    (script,) = re.findall(r"<script>(.*?)</script>", html, re.S)
    blobs = _blobs(html.encode())
    harness = tmp_path / "harness.js"
    harness.write_text(
        "const crypto = require('crypto');\nconst seen = [];\n"
        "const hash = b => crypto.createHash('sha256').update(b).digest('hex');\n"
        "globalThis.document = {getElementById: () => null, head: {appendChild: s => {\n"
        "  seen.push(hash(Buffer.from(s.textContent, 'utf8')));\n"
        "  globalThis.MeshCat = {Viewer: class {handle_command_bytearray(b) {\n"
        "    seen.push(hash(b)); if (seen.length === " + str(len(blobs)) + ") "
        "console.log(JSON.stringify(seen)); }}};}},\n"
        "  createElement: () => ({})};\n" + script)
    run = subprocess.run([NODE, str(harness)], capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    assert json.loads(run.stdout) == [hashlib.sha256(blob).hexdigest() for blob in blobs]


def test_live_display_listens_on_localhost_only(cartpole):
    problem, xs = cartpole
    display = viz.show(problem, xs[::10])
    try:
        assert display.viewer.url().startswith("http://127.0.0.1:")
        (server,) = [pid for pid in _children() if b"meshcat" in _cmdline(pid)]
        listening = _listening(server)
        assert len(listening) >= 2  # ZeroMQ and the web server
        assert all(address.startswith("127.0.0.1:") for address in listening), listening
    finally:
        viz.stop_server()
    assert not Path(f"/proc/{server}").exists()
    assert not set(listening) & set(_listening_anywhere())


def test_bad_input_raises(cartpole, panda, tmp_path):
    problem, xs = cartpole
    model, visual = viz.cartpole_models()
    html = tmp_path / "unused.html"
    with pytest.raises(ValueError, match="xs"):
        viz.export_html(problem, xs[:, :3], html)
    with pytest.raises(ValueError, match="xs"):
        viz.show((model, visual), np.full((3, 4), np.nan), dt=0.1)
    with pytest.raises(ValueError, match="visual_model"):
        viz.export_html((model, None), xs, html, dt=0.1)
    with pytest.raises(ValueError, match="robot_model"):
        lq = dk.LQModel(np.eye(2), np.ones((2, 1)))
        viz.show(dk.ShootingProblem(np.zeros(2), [lq] * 3, lq), np.zeros((4, 2)))
    with pytest.raises(ValueError, match="dt"):
        viz.show((model, visual), xs)
    with pytest.raises(ValueError, match=r"markers\[0\]"):
        viz.export_html(panda[0], panda[1], html, markers=[[0.0, 1.0]])
    assert not html.exists()
    assert not [pid for pid in _children() if b"meshcat" in _cmdline(pid)]  # no server


def _children() -> list[int]:
    """The pids of this process's children."""
    me = str(os.getpid())
    pids = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if fields[1] == me:
            pids.append(int(stat.parent.name))
    return pids


def _cmdline(pid: int) -> bytes:
    return Path(f"/proc/{pid}/cmdline").read_bytes()


def _listening(pid: int) -> list[str]:
    """'address:port' of every TCP socket (IPv4 or IPv6) that process ``pid`` listens on."""
    inodes = set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        target = os.readlink(fd)
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    return _listening_anywhere(inodes)


def _listening_anywhere(inodes: set[str] | None = None) -> list[str]:
    """'address:port' of the listening TCP sockets of /proc/net/tcp and tcp6 (those with
    one of ``inodes`` if given)."""
    found = []
    for table in ("tcp", "tcp6"):
        for line in Path(f"/proc/net/{table}").read_text().splitlines()[1:]:
            fields = line.split()
            if fields[3] == "0A" and (inodes is None or fields[9] in inodes):  # LISTEN
                found.append(_address(fields[1]))
    return found


def _address(hex_address: str) -> str:
    """'127.0.0.1:7000' from /proc/net/tcp's '0100007F:1B58' (IPv6 likewise)."""
    ip, port = hex_address.split(":")
    raw = bytes.fromhex(ip)
    if sys.byteorder == "little":  # the kernel prints 32-bit words in host order
        raw = b"".join(raw[i:i + 4][::-1] for i in range(0, len(raw), 4))
    family = socket.AF_INET if len(raw) == 4 else socket.AF_INET6
    return f"{socket.inet_ntop(family, raw)}:{int(port, 16)}"
