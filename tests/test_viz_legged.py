"""The display of legged problems: contact forces as animated arrows, foot targets as
markers, Collada files whose meshes differ in texture coordinates (ANYmal's trunk), and
the forces read from a problem's contact nodes (:func:`ddpkit.viz.contact_forces`)."""

from __future__ import annotations

import base64
import gzip
import re

import numpy as np
import pinocchio as pin
import pytest
import umsgpack

from ddpkit import viz
from ddpkit.problems._common import load_robot

from test_viz import _screenshot, needs_chromium

FEET = ("LF_FOOT", "RF_FOOT", "LH_FOOT", "RH_FOOT")


@pytest.fixture(scope="module")
def anymal():
    """ANYmal's kinematic model and its standing configuration."""
    robot = load_robot("anymal", (), "standing")
    return robot.model, robot.q_ref


def _feet(model, q) -> dict:
    data = model.createData()
    pin.framesForwardKinematics(model, data, q)
    return {name: data.oMf[model.getFrameId(name)].translation.copy() for name in FEET}


def _walk(model, q0, T: int = 8):
    """T configurations moving forward and made-up forces: the weight shared by the feet,
    pushing forward, the right front foot in the air at states 3 and 4."""
    qs = np.tile(q0, (T, 1))
    qs[:, 0] = np.linspace(0.0, 0.1, T)
    weight = pin.computeTotalMass(model) * 9.81
    forces = []
    for k, q in enumerate(qs):
        feet = _feet(model, q)
        forces.append({name: (feet[name], np.array([5.0 * k, 0.0, weight / 4]))
                       for name in FEET if not (name == "RF_FOOT" and k in (3, 4))})
    return qs, forces


def _commands(html) -> list[dict]:
    """The meshcat commands of an exported page (the viewer's script left out)."""
    blobs = re.findall(rb'"([A-Za-z0-9+/]{40,}=*)"', html.read_bytes())
    return [umsgpack.unpackb(gzip.decompress(base64.b64decode(blob))) for blob in blobs[1:]]


def _tracks(commands, path: str) -> dict:
    """{property: [(time, value), ...]} of the animation of the node ``path``."""
    (animate,) = [c for c in commands if c["type"] == "set_animation"]
    (clip,) = [a["clip"] for a in animate["animations"] if a["path"] == f"/meshcat/{path}"]
    return {t["name"]: [(k["time"], k["value"]) for k in t["keys"]] for t in clip["tracks"]}


def test_forces_are_arrows_from_the_feet_hidden_out_of_contact(anymal, tmp_path):
    model, q0 = anymal
    qs, forces = _walk(model, q0)
    scale = 2e-3
    html = viz.export_html((model, pin.GeometryModel()), qs, tmp_path / "walk.html",
                           dt=0.1, forces=forces, force_scale=scale)
    commands = _commands(html)
    objects = {c["path"] for c in commands if c["type"] == "set_object"}
    for name in FEET:
        assert {f"/meshcat/forces/{name}/shaft", f"/meshcat/forces/{name}/head"} <= objects
    tracks = _tracks(commands, "forces/RF_FOOT")
    assert [v for _, v in tracks[".visible"]] == [True, True, True, False, False, True,
                                                  True, True]
    # every state in contact: the arrow starts at the foot, along the force, its length
    # scale |f| (the shaft to the head's base, the head to the tip)
    shaft = dict(_tracks(commands, "forces/RF_FOOT/shaft")[".scale"])
    head = dict(_tracks(commands, "forces/RF_FOOT/head")[".position"])
    for (k, position), (_, quaternion) in zip(tracks[".position"], tracks[".quaternion"]):
        foot, force = forces[int(k)]["RF_FOOT"]
        assert position == pytest.approx(foot, abs=1e-9)
        x, y, z, w = quaternion
        along = pin.Quaternion(w, x, y, z).matrix()[:, 1]  # the arrow's axis is its y
        assert along == pytest.approx(force / np.linalg.norm(force), abs=1e-9)
        length = scale * np.linalg.norm(force)
        assert shaft[k][1] == pytest.approx(length - viz.HEAD_LENGTH)
        assert head[k][1] == pytest.approx(length - viz.HEAD_LENGTH / 2)
    assert len(tracks[".position"]) == 6
    # the scene before the animation plays: state 0
    (static,) = [c for c in commands if c["type"] == "set_transform"
                 and c["path"] == "/meshcat/forces/RF_FOOT"]
    assert np.reshape(static["matrix"], (4, 4)).T[:3, 3] == pytest.approx(forces[0]["RF_FOOT"][0])


def test_default_force_scale_draws_the_weight_as_tall_as_the_com(anymal):
    """Four feet sharing the weight draw four arrows a quarter of the CoM's height."""
    model, q0 = anymal
    qs, forces = _walk(model, q0, T=2)
    forces[0] = {name: (p, np.array([0.0, 0.0, f[2]])) for name, (p, f) in forces[0].items()}
    scene = viz._scene((model, pin.GeometryModel()), qs, 0.1, None, forces=forces)
    com = pin.centerOfMass(model, model.createData(), qs[0])
    ground = min(p[2] for p, _ in forces[0].values())
    lengths = [np.linalg.norm(v) for _, v, _ in scene.arrows[0].values()]
    assert lengths == pytest.approx([(com[2] - ground) / 4] * 4)


def test_forces_of_the_running_nodes_only(anymal):
    """T - 1 dicts: one per running node; the last state draws no arrow."""
    model, q0 = anymal
    qs, forces = _walk(model, q0, T=3)
    scene = viz._scene((model, pin.GeometryModel()), qs, 0.1, None, forces=forces[:2])
    assert len(scene.arrows) == 2 and all(len(node) == 4 for node in scene.arrows)


@pytest.mark.parametrize("keywords, message", [
    (dict(forces=[{}] * 5), r"forces: expected 3 or 2 dicts"),
    (dict(forces=[{}, [], {}]), r"forces\[1\]: expected a dict"),
    (dict(forces=[{"LF_FOOT": (np.zeros(3),)}] * 3), r"forces\[0\]\['LF_FOOT'\]: expected "
                                                      r"\(position, force\)"),
    (dict(forces=[{"LF_FOOT": (np.zeros(3), [0.0, np.nan, 1.0])}] * 3), "force"),
    (dict(forces=[{}] * 3, force_scale=-1.0), "force_scale: expected a positive"),
    (dict(us=np.zeros((2, 12))), "us: the forces at"),
])
def test_bad_forces_raise(anymal, keywords, message, tmp_path):
    model, q0 = anymal
    qs = np.tile(q0, (3, 1))
    with pytest.raises(ValueError, match=message):
        viz.export_html((model, pin.GeometryModel()), qs, tmp_path / "x.html", dt=0.1,
                        **keywords)
    assert not (tmp_path / "x.html").exists()


#: Two triangles of one Collada file: the first with texture coordinates, the second
#: without (as ANYmal's trunk, whose meshes meshcat's viewer then fails to merge).
_MESH = """<mesh><source id="{g}-positions"><float_array id="{g}-positions-array" count="9">
{points}</float_array><technique_common><accessor source="#{g}-positions-array" count="3"
stride="3"><param name="X" type="float"/><param name="Y" type="float"/><param name="Z"
type="float"/></accessor></technique_common></source>{uv_source}<vertices id="{g}-vertices">
<input semantic="POSITION" source="#{g}-positions"/></vertices><triangles count="1">
<input semantic="VERTEX" source="#{g}-vertices" offset="0"/>{uv_input}<p>{p}</p></triangles>
</mesh>"""
_UV_SOURCE = """<source id="{g}-map"><float_array id="{g}-map-array" count="2">0.5 0.5
</float_array><technique_common><accessor source="#{g}-map-array" count="1" stride="2"><param
name="S" type="float"/><param name="T" type="float"/></accessor></technique_common></source>"""
_DAE = """<?xml version="1.0" encoding="utf-8"?>
<COLLADA xmlns="http://www.collada.org/2005/11/COLLADASchema" version="1.4.1">
<asset><unit name="meter" meter="1"/><up_axis>Z_UP</up_axis></asset>
<library_geometries>{geometries}</library_geometries>
<library_visual_scenes><visual_scene id="Scene">{nodes}</visual_scene></library_visual_scenes>
<scene><instance_visual_scene url="#Scene"/></scene></COLLADA>"""


def _dae(textured: tuple[bool, ...]) -> str:
    geometries, nodes = [], []
    for i, uv in enumerate(textured):
        g = f"g{i}"
        x = 0.6 * i - 0.6  # two upright triangles side by side
        points = f"{x} 0 -0.3  {x + 0.6} 0 -0.3  {x + 0.3} 0 0.3"
        mesh = _MESH.format(g=g, points=points, uv_source=_UV_SOURCE.format(g=g) if uv else "",
                            uv_input=(f'<input semantic="TEXCOORD" source="#{g}-map" offset="1"'
                                      ' set="0"/>') if uv else "",
                            p="0 0 1 0 2 0" if uv else "0 1 2")
        geometries.append(f'<geometry id="{g}" name="{g}">{mesh}</geometry>')
        nodes.append(f'<node id="n{i}"><instance_geometry url="#{g}"/></node>')
    return _DAE.format(geometries="".join(geometries), nodes="".join(nodes))


def test_uniform_dae_gives_every_mesh_texture_coordinates():
    text = _dae((True, False))
    fixed = viz._uniform_dae(text)
    meshes = re.findall(r"<mesh>.*?</mesh>", fixed, re.S)
    assert all('semantic="TEXCOORD"' in mesh for mesh in meshes)
    assert meshes[0] == re.findall(r"<mesh>.*?</mesh>", text, re.S)[0]  # untouched
    # the added coordinates: a zero pair per vertex, indexed as the vertices (offset 0)
    assert re.search(r'count="6">0 0 0 0 0 0</float_array>', meshes[1])
    assert re.search(r'<input semantic="TEXCOORD" source="#ddpkit-uv-0" offset="0"', meshes[1])
    for same in (_dae((False, False)), _dae((True, True))):
        assert viz._uniform_dae(same) == same


def _mesh_scene(path) -> pin.GeometryModel:
    """A visual model of one Collada file on the universe."""
    import coal

    geometry = pin.GeometryModel()
    obj = pin.GeometryObject("mesh", 0, 0, pin.SE3.Identity(), coal.BVHModelOBBRSS())
    obj.meshPath = str(path)
    obj.meshScale = np.ones(3)
    geometry.addGeometryObject(obj)
    return geometry


@needs_chromium
def test_browser_draws_mixed_meshes_and_hides_an_arrow_out_of_contact(anymal, tmp_path):
    """Two pages of a Collada file whose meshes differ in texture coordinates, a red
    marker and one foot's arrow, pushing at every state or at state 0 only. The marker
    shows that the page went on after the file (without the completed coordinates the
    viewer drew nothing of it and nothing after it); the screenshots, taken about 1 s into
    the animation, differ by the arrow, hidden in the second page."""
    model, q0 = anymal
    (tmp_path / "mixed.dae").write_text(_dae((True, False)))
    visual = (model, _mesh_scene(tmp_path / "mixed.dae"))
    qs = np.tile(q0, (20, 1))
    foot = _feet(model, q0)["LF_FOOT"]
    push = [{"LF_FOOT": (foot, np.array([0.0, 0.0, 600.0]))}]  # 0.6 m
    always, first = (_screenshot(viz.export_html(
        visual, qs, tmp_path / f"{name}.html", dt=0.1, markers=[[0.0, 0.0, 0.8]],
        forces=forces, force_scale=1e-3))
        for name, forces in (("always", push * 20), ("first", push + [{}] * 19)))
    red = (first[..., 0] > 150) & (first[..., 1] < 80) & (first[..., 2] < 80)
    assert red.sum() > 100
    # the same scene, camera and animation length: the arrow is all that differs
    assert (np.abs(always - first).max(axis=2) > 40).sum() > 400


# -- the forces and targets of a problem's contact nodes -----------------------------------

def _step_problem(model, q0, reference=pin.LOCAL_WORLD_ALIGNED, dt=0.02):
    """Two nodes on four feet, one on three (the right front foot swinging to a target),
    its touch-down (an impulse node, with its footstep), a terminal node on four feet."""
    import ddpkit as dk

    state = dk.StateMultibody(model)
    actuation = dk.ActuationFloatingBase(state)
    nu = actuation.nu

    def contacts(feet, gains=(0.0, 50.0)):
        ids = dk.ContactSet(state)
        for foot in feet:
            ids.add(foot, dk.Contact3D(state, foot, None, reference, gains))
        return ids

    def costs(n, **targets):
        total = dk.CostSum(state, n)
        total.add("state", dk.ResidualState(state, np.r_[q0, np.zeros(model.nv)], n), 1.0)
        for foot, target in targets.items():
            total.add(foot, dk.ResidualFrameTranslation(state, foot, target, n), 1e3)
        return total

    swing, step = np.array([0.4, -0.2, 0.05]), np.array([0.45, -0.2, 0.0])
    support = dk.IntegratedSemiImplicitEuler(
        dk.ContactFwdDynamics(state, actuation, contacts(FEET), costs(nu)), dt)
    three = dk.IntegratedSemiImplicitEuler(dk.ContactFwdDynamics(
        state, actuation, contacts([f for f in FEET if f != "RF_FOOT"]),
        costs(nu, RF_FOOT=swing)), dt)
    touchdown = dk.ImpulseFwdDynamics(state, contacts(["RF_FOOT"], (0.0, 0.0)),
                                      costs(0, RF_FOOT=step))
    terminal = dk.IntegratedSemiImplicitEuler(
        dk.ContactFwdDynamics(state, actuation, contacts(FEET), costs(nu)), dt)
    x0 = np.r_[q0, np.zeros(model.nv)]
    problem = dk.ShootingProblem(x0, [support, support, three, touchdown], terminal)
    return problem, swing, step


def _rotated(q0):
    """The standing configuration with the base turned (yaw 0.6, roll 0.1 rad)."""
    q = q0.copy()
    q[3:7] = pin.Quaternion(pin.rpy.rpyToMatrix(0.1, 0.0, 0.6)).coeffs()
    return q


def test_contact_forces_of_a_problem_hold_the_robot(anymal):
    """At rest under the quasi-static controls each contact node's forces carry the
    weight; a swinging foot has none; an impulse node gives the impulses of its landing
    foot; the positions are the feet's."""
    model, q0 = anymal
    problem, _, _ = _step_problem(model, q0)
    xs = np.tile(problem.x0, (problem.N + 1, 1))
    xs[3:, model.nq + 2] = -0.3  # the landing foot comes down at 0.3 m/s
    us = problem.quasi_static(xs)
    nodes = viz.contact_forces(problem, xs, us)
    weight = pin.computeTotalMass(model) * np.linalg.norm(model.gravity.linear)
    assert [sorted(node) for node in nodes] == [sorted(FEET)] * 2 + [
        sorted(set(FEET) - {"RF_FOOT"}), ["RF_FOOT"]]
    for node in nodes[:3]:
        total = sum(force for _, force in node.values())
        assert total == pytest.approx([0.0, 0.0, weight], abs=1e-6 * weight)
    feet = _feet(model, q0)
    for name, (position, _) in nodes[0].items():
        assert position == pytest.approx(feet[name], abs=1e-12)
    # the impulse stops the foot: upwards, what the stack holds
    (impulse_stack,) = [stack for m, a, b, stack in problem.runs if a == 3]
    assert nodes[3]["RF_FOOT"][1] == pytest.approx(impulse_stack.f[0], abs=1e-12)
    assert nodes[3]["RF_FOOT"][1][2] > 0.1


def test_local_forces_are_turned_to_the_world(anymal):
    """The same nodes with their forces in the feet's own axes (pin.LOCAL), the base
    turned: the same world forces once turned by each foot's rotation."""
    model, q0 = anymal
    q = _rotated(q0)
    world, _, _ = _step_problem(model, q)
    local, _, _ = _step_problem(model, q, pin.LOCAL)
    xs = np.tile(world.x0, (world.N + 1, 1))
    us = world.quasi_static(xs)
    expected = viz.contact_forces(world, xs, us)
    got = viz.contact_forces(local, xs, local.quasi_static(xs))
    (raw,) = [stack.differential.f[0] for m, a, b, stack in local.runs if a == 0]
    assert np.abs(raw[:3] - expected[0]["LF_FOOT"][1]).max() > 1.0  # they do differ raw
    for mine, theirs in zip(got, expected):
        assert mine.keys() == theirs.keys()
        for name in mine:
            assert mine[name][1] == pytest.approx(theirs[name][1], abs=1e-6)


def test_local_wrenches_are_turned_to_the_world():
    """Talos' soles on 6D contacts, the base turned: the linear part of a LOCAL wrench,
    turned by the sole's rotation, is the LOCAL_WORLD_ALIGNED one, and both feet carry the
    weight."""
    import ddpkit as dk

    robot = load_robot("talos_legs", (), "half_sitting")
    model, q = robot.model, _rotated(robot.q_ref)
    state = dk.StateMultibody(model)
    actuation = dk.ActuationFloatingBase(state)
    forces, raw = {}, {}
    for reference in (pin.LOCAL, pin.LOCAL_WORLD_ALIGNED):
        contacts = dk.ContactSet(state)
        for sole in ("left_sole_link", "right_sole_link"):
            contacts.add(sole, dk.Contact6D(state, sole, None, reference, (0.0, 30.0)))
        node = dk.IntegratedSemiImplicitEuler(
            dk.ContactFwdDynamics(state, actuation, contacts), 0.03)
        problem = dk.ShootingProblem(np.r_[q, np.zeros(model.nv)], [node], node)
        xs = np.tile(problem.x0, (2, 1))
        (forces[reference],) = viz.contact_forces(problem, xs, problem.quasi_static(xs))
        raw[reference] = problem.runs[0][3].differential.f[0, :3]
    assert np.abs(raw[pin.LOCAL] - raw[pin.LOCAL_WORLD_ALIGNED]).max() > 1.0
    for sole, (position, force) in forces[pin.LOCAL].items():
        assert force == pytest.approx(forces[pin.LOCAL_WORLD_ALIGNED][sole][1], abs=1e-6)
    weight = pin.computeTotalMass(model) * np.linalg.norm(model.gravity.linear)
    total = sum(force for _, force in forces[pin.LOCAL].values())
    assert total == pytest.approx([0.0, 0.0, weight], abs=1e-6 * weight)


def test_foot_targets_and_the_drawn_problem(anymal, tmp_path):
    import ddpkit as dk

    model, q0 = anymal
    problem, swing, step = _step_problem(model, q0)
    targets = viz.foot_targets(problem)
    assert [(t.node, t.frame, t.touchdown) for t in targets] == [
        (2, "RF_FOOT", False), (3, "RF_FOOT", True)]
    assert targets[0].position == pytest.approx(swing)
    assert targets[1].position == pytest.approx(step)
    assert viz.foot_targets(dk.problems.panda_reaching(N=2)) == []  # no foot there
    # drawn: forces blue, the impulse orange as p / dt, the targets as markers
    problem.info = dk.problems.ProblemInfo(robot_model=model, visual_model=pin.GeometryModel(),
                                           dt=0.02)
    xs = np.tile(problem.x0, (problem.N + 1, 1))
    xs[3:, model.nq + 2] = -0.3
    us = problem.quasi_static(xs)
    scene = viz._scene(problem, xs, None, None, us=us, force_scale=1e-3)
    impulse = viz.contact_forces(problem, xs, us)[3]["RF_FOOT"][1]
    origin, vector, is_impulse = scene.arrows[3]["RF_FOOT"]
    assert is_impulse and vector == pytest.approx(1e-3 * impulse / 0.02)
    assert not any(is_impulse for node in scene.arrows[:3] for _, _, is_impulse in node.values())
    assert [touchdown for _, touchdown in scene.footsteps] == [False, True]
    commands = _commands(viz.export_html(problem, xs, tmp_path / "step.html", us=us))
    objects = {c["path"] for c in commands if c["type"] == "set_object"}
    assert {"/meshcat/impulses/RF_FOOT/head", "/meshcat/forces/RF_FOOT/head",
            "/meshcat/footsteps/0", "/meshcat/footsteps/1"} <= objects
