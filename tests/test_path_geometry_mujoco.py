"""Muscle path lengths of ``models/lumbar-spine.json`` against MuJoCo running MyoTorso.

For 200 seeded random postures of MyoTorso's three master joints (flex_extension, lat_bending,
axial_rotation; the lumbar joints and Abs_r3 follow by their equality ratios), MuJoCo gives the
world poses of lumbar1..lumbar5 and Abdomen and the 210 tendon lengths. The poses, re-expressed in
the sacrum frame, are fed to

* ``test_model_file_reproduces_myotorso_in_mujoco``: a MuJoCo model built from the JSON file alone
  (mocap bodies carrying its points, wrap surfaces and side points), which checks the data of the
  file through MuJoCo's own path code; and
* ``test_rust_path_lengths_match_mujoco``: the Rust implementation, through
  ``sim-tool path-lengths --model lumbar-spine`` (postures as JSON on stdin, lengths as JSON on
  stdout). The binary is ``$ARTISYNTH_SIM_TOOL`` or ``<repo>/target/release/sim-tool``; the test is
  skipped when it is missing.

``LTpT_T12_l`` is mirrored from ``LTpT_T12_r`` in the file (docs/model.md, Muscles), so it is
compared with MuJoCo's ``LTpT_T12_r`` at the mirrored posture (lateral bending and axial rotation
negated). The whole module is skipped when ``mujoco`` or ``myo_sim`` cannot be imported.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

mujoco = pytest.importorskip(
    "mujoco", reason="mujoco is not installed (pip install -c models/tools/constraints.txt mujoco)"
)
pytest.importorskip("myo_sim", reason="myo_sim is not installed (pip install -c models/tools/constraints.txt myo-sim)")
np = pytest.importorskip("numpy")

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "models" / "tools"))

import myotorso as mt  # noqa: E402

MODEL_FILE = REPO / "models" / "lumbar-spine.json"
N_POSTURES = 200
SEED = 20240611
MIRRORED = {"LTpT_T12_l": "LTpT_T12_r"}
BODIES = ("L1", "L2", "L3", "L4", "L5", "abdomen")


@dataclass
class Reference:
    """MuJoCo's answer for the sampled postures."""

    postures: list[dict[str, dict[str, list[float]]]]  # our body -> pose in the sacrum frame
    lengths: dict[str, list[float]]  # muscle -> length per posture (m), mirrored muscles mapped


def _poses(view: mt.SacrumView) -> dict[str, dict[str, list[float]]]:
    return {
        name: {"position": [float(x) for x in f.pos], "orientation": [float(x) for x in mt.mat_to_quat(f.rot)]}
        for name, f in view.our_poses().items()
    }


@pytest.fixture(scope="module")
def reference() -> Reference:
    model = mt.load_model()
    data = mujoco.MjData(model)
    ranges = mt.master_ranges(model)
    rng = np.random.default_rng(SEED)
    postures: list[dict[str, dict[str, list[float]]]] = []
    lengths: dict[str, list[float]] = {}
    for _ in range(N_POSTURES):
        fe, lb, ar = (float(rng.uniform(*ranges[j])) for j in mt.MASTER_JOINTS)
        mt.set_posture(model, data, fe, lb, ar)
        mujoco.mj_fwdPosition(model, data)
        postures.append(_poses(mt.SacrumView(model, data)))
        here = mt.tendon_lengths(model, data)
        mt.set_posture(model, data, fe, -lb, -ar)
        mujoco.mj_fwdPosition(model, data)
        mirrored = mt.tendon_lengths(model, data)
        for name, value in here.items():
            lengths.setdefault(name, []).append(mirrored[MIRRORED[name]] if name in MIRRORED else value)
    return Reference(postures, lengths)


def _compare(names: list[str], got: Any, reference: Reference, label: str) -> tuple[float, float, float, str]:
    """Print and return (median abs mm, max abs mm, worst relative, its muscle)."""
    got = np.asarray(got, dtype=np.float64)
    assert got.shape == (N_POSTURES, len(names)), f"{label}: lengths have shape {got.shape}"
    assert sorted(names) == sorted(reference.lengths), f"{label}: muscle names differ from MyoTorso's"
    want = np.array([reference.lengths[n] for n in names]).T
    err = np.abs(got - want)
    rel = err / want
    worst = np.unravel_index(int(np.argmax(rel)), rel.shape)
    median_mm = float(statistics.median(err.ravel())) * 1000
    max_mm = float(err.max()) * 1000
    print(
        f"\n{label}: {N_POSTURES} postures x {len(names)} muscles: median |error| {median_mm:.3g} mm, "
        f"max |error| {max_mm:.3g} mm ({names[int(np.unravel_index(int(np.argmax(err)), err.shape)[1])]}), "
        f"worst relative {rel.max() * 100:.3g} % ({names[int(worst[1])]}, posture {int(worst[0])})"
    )
    return median_mm, max_mm, float(rel.max()), names[int(worst[1])]


def _mjcf_from_model_file(spec: dict[str, Any]) -> str:
    """A MuJoCo model holding only what the JSON file says: mocap bodies, sites, wrap geoms, tendons."""
    import xml.etree.ElementTree as ET

    def fmt(v: list[float]) -> str:
        return " ".join(repr(float(x)) for x in v)

    root = ET.Element("mujoco", {"model": "from-json"})
    ET.SubElement(root, "compiler", angle="radian")
    world = ET.SubElement(root, "worldbody")
    bodies = {}
    for i, b in enumerate(spec["bodies"]):
        attrs = {"name": b["name"], "pos": fmt(b["position"]), "quat": fmt(b["orientation"])}
        if i > 0:
            attrs["mocap"] = "true"
        bodies[b["name"]] = ET.SubElement(world, "body", attrs)
    surfaces = {}
    for w in spec["wrap_surfaces"]:
        surfaces[w["name"]] = w
        size = f"{w['radius']!r} 0.2" if w["kind"] == "cylinder" else f"{w['radius']!r}"
        ET.SubElement(
            bodies[w["body"]], "geom",
            {"name": w["name"], "type": w["kind"], "size": size, "pos": fmt(w["position"]),
             "quat": fmt(w["orientation"]), "contype": "0", "conaffinity": "0"},
        )  # fmt: skip
    tendons = ET.SubElement(root, "tendon")
    for m in spec["muscles"]:
        t = ET.SubElement(tendons, "spatial", {"name": m["name"]})
        for k, e in enumerate(m["path"]):
            if e["type"] == "point":
                site = f"{m['name']}#{k}"
                ET.SubElement(bodies[e["body"]], "site", {"name": site, "pos": fmt(e["position"])})
                ET.SubElement(t, "site", {"site": site})
            else:
                attrs = {"geom": e["surface"]}
                if e["side"] is not None:
                    side = f"{m['name']}#{k}side"
                    ET.SubElement(bodies[surfaces[e["surface"]]["body"]], "site", {"name": side, "pos": fmt(e["side"])})
                    attrs["sidesite"] = side
                ET.SubElement(t, "geom", attrs)
    return ET.tostring(root, encoding="unicode")


def test_model_file_reproduces_myotorso_in_mujoco(reference: Reference) -> None:
    spec = json.loads(MODEL_FILE.read_text())
    model = mujoco.MjModel.from_xml_string(_mjcf_from_model_file(spec))
    data = mujoco.MjData(model)
    names = [mt.name_of(model, mujoco.mjtObj.mjOBJ_TENDON, t) for t in range(model.ntendon)]
    mocap = {
        mt.name_of(model, mujoco.mjtObj.mjOBJ_BODY, b): int(model.body_mocapid[b])
        for b in range(model.nbody)
        if model.body_mocapid[b] >= 0
    }
    assert set(mocap) == set(BODIES)
    got = []
    for posture in reference.postures:
        for name, pose in posture.items():
            data.mocap_pos[mocap[name]] = pose["position"]
            data.mocap_quat[mocap[name]] = pose["orientation"]
        mujoco.mj_fwdPosition(model, data)
        got.append(data.ten_length.copy())
    _, max_mm, _, _ = _compare(names, got, reference, "model file through MuJoCo")
    assert max_mm < 1e-3, "the model file's geometry must reproduce MyoTorso to well under a micrometre"


def _sim_tool() -> Path:
    return Path(os.environ.get("ARTISYNTH_SIM_TOOL", REPO / "target" / "release" / "sim-tool"))


def test_rust_path_lengths_match_mujoco(reference: Reference) -> None:
    tool = _sim_tool()
    if not tool.is_file():
        pytest.skip(f"sim-tool not found at {tool} (build it with `cargo build --release` or set ARTISYNTH_SIM_TOOL)")
    request = json.dumps({"postures": reference.postures})
    proc = subprocess.run(
        [str(tool), "path-lengths", "--model", "lumbar-spine"],
        input=request, capture_output=True, text=True, cwd=REPO, timeout=300, check=False,
    )  # fmt: skip
    assert proc.returncode == 0, f"sim-tool failed ({proc.returncode}): {proc.stderr[-2000:]}"
    answer = json.loads(proc.stdout)
    median_mm, _, worst_rel, worst_name = _compare(answer["muscles"], answer["lengths"], reference, "Rust sim-tool")
    assert median_mm < 0.5, f"median path-length error {median_mm:.3f} mm"
    assert worst_rel < 0.01, f"worst relative path-length error {worst_rel * 100:.2f} % ({worst_name})"
