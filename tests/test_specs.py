"""The shipped angle specs, one per public marker set: known joint angles come back, the
automatic choice picks the right spec (aliases included), and real captures give plausible
angles.

Ground truth comes from forward kinematics written here from the joint axes in
``sim.joints`` (a rigid upright trunk, hinges in series as MuJoCo composes them). Each
marker set's markers are fixed to the posed segments where the spec assumes them: a point
the spec takes for a joint centre (``RELB``, mid(``RWRA``, ``RWRB``), mid(``RASI``,
``RPSI``)) is that centre, frame markers sit level and symmetric on the trunk. So these
tests check each spec's mapping (planes, signs, offsets, aliases), not the anatomical error
of skin markers; the real captures below check that.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from _helpers import NEXUS_GAIT
from _helpers import joint_chain as _chain
from _helpers import rotations_about as _rot

from dance.core.errors import InputError
from mocap.angles import SPECS_DIR, angles_stage, compute_angles, find_spec, load_spec, read_angles, shipped_specs
from mocap.formats import read_c3d
from mocap.markers import MarkerTable, write_markers
from sim.joints import JOINT_NAMES, joint

SIDES = (("r", "R", -1.0), ("l", "L", 1.0))  # robot prefix, marker prefix, lateral sign of y


# ---------------------------------------------------------------------------------------
# a posed skeleton
# ---------------------------------------------------------------------------------------
#: Random smooth motion per joint hinge (degrees): elbows and knees stay bent so the
#: internal rotations (shoulder_z, hip_z) are defined.
_MOTION_DEG = {"shoulder_x": (-80, 80), "shoulder_y": (-50, 50), "shoulder_z": (-80, 80), "elbow_x": (25, 140),
               "hip_x": (-30, 80), "hip_y": (-20, 40), "hip_z": (-40, 40), "knee_x": (25, 120),
               "ankle_x": (-30, 30), "ankle_y": (-20, 20)}


def _motion(n: int, seed: int = 0, still: tuple[str, ...] = ()) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    t = np.arange(n) / 100.0
    q = {}
    for name in JOINT_NAMES:
        lo, hi = np.radians(_MOTION_DEG[name[2:]])
        phase = 2 * np.pi * rng.uniform(0.2, 0.9) * t + rng.uniform(0, 6.3)
        q[name] = np.zeros(n) if name[2:] in still else (lo + hi) / 2 + (hi - lo) / 2 * np.sin(phase)
    return q


def _segments(q: dict[str, np.ndarray]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per segment: origin (n, 3) and orientation (n, 3, 3) in trunk coordinates (mm)."""
    n = len(q["r_elbow_x"])
    eye = np.broadcast_to(np.eye(3), (n, 3, 3))
    seg = {"trunk": (np.zeros((n, 3)), eye)}
    down = np.array([0.0, 0.0, -1.0])
    for s, _, y in SIDES:
        lateral = np.array([0.0, y, 0.0])  # the arm in the T-pose
        upper = _chain(q, [f"{s}_shoulder_x", f"{s}_shoulder_y", f"{s}_shoulder_z"])
        fore = upper @ _rot(joint(f"{s}_elbow_x").axis, q[f"{s}_elbow_x"])
        shoulder = np.broadcast_to([0.0, 180.0 * y, 1450.0], (n, 3))
        elbow = shoulder + 300.0 * upper @ lateral
        seg[f"{s}_upper"] = (shoulder, upper)
        seg[f"{s}_fore"] = (elbow, fore)
        seg[f"{s}_hand"] = (elbow + 260.0 * fore @ lateral, fore)
        thigh = _chain(q, [f"{s}_hip_x", f"{s}_hip_y", f"{s}_hip_z"])
        shank = thigh @ _rot(joint(f"{s}_knee_x").axis, q[f"{s}_knee_x"])
        foot = shank @ _rot(joint(f"{s}_ankle_x").axis, q[f"{s}_ankle_x"]) @ _rot(joint(f"{s}_ankle_y").axis,
                                                                                  q[f"{s}_ankle_y"])
        hip = np.broadcast_to([0.0, 95.0 * y, 950.0], (n, 3))
        knee = hip + 450.0 * thigh @ down
        seg[f"{s}_thigh"] = (hip, thigh)
        seg[f"{s}_shank"] = (knee, shank)
        seg[f"{s}_foot"] = (knee + 430.0 * shank @ down, foot)
    return seg


def _plugin_gait_places() -> dict[str, tuple[str, tuple[float, float, float]]]:
    """Plug-in-Gait markers: (segment, offset in the segment's frame, mm)."""
    places = {"C7": ("trunk", (-70, 0, 1500)), "CLAV": ("trunk", (70, 0, 1470)),
              "T10": ("trunk", (-90, 0, 1250)), "STRN": ("trunk", (90, 0, 1280))}
    for s, S, y in SIDES:
        places |= {
            f"{S}SHO": (f"{s}_upper", (0, 0, 0)), f"{S}ELB": (f"{s}_fore", (0, 0, 0)),
            f"{S}WRA": (f"{s}_hand", (25, 0, 0)), f"{S}WRB": (f"{s}_hand", (-25, 0, 0)),
            f"{S}ASI": ("trunk", (60, 95 * y + 30 * y, 950)), f"{S}PSI": ("trunk", (-60, 95 * y - 30 * y, 950)),
            f"{S}KNE": (f"{s}_shank", (0, 0, 0)), f"{S}ANK": (f"{s}_foot", (0, 0, 0)),
            f"{S}HEE": (f"{s}_foot", (-60, 0, -50)), f"{S}TOE": (f"{s}_foot", (140, 0, -50)),
        }
    return places


def _optitrack_places() -> dict[str, tuple[str, tuple[float, float, float]]]:
    places = {"BackTop": ("trunk", (-90, 0, 1480)), "Chest": ("trunk", (100, 0, 1400)),
              "BackLeft": ("trunk", (-90, 100, 1250)), "BackRight": ("trunk", (-90, -100, 1250))}
    for s, S, y in SIDES:
        places |= {
            f"{S}ShoulderTop": (f"{s}_upper", (0, 0, 0)), f"{S}ElbowOut": (f"{s}_fore", (0, 0, 0)),
            f"{S}WristOut": (f"{s}_hand", (25, 0, 0)), f"{S}WristIn": (f"{s}_hand", (-25, 0, 0)),
            f"Waist{S}Front": ("trunk", (60, 125 * y, 950)), f"Waist{S}Back": ("trunk", (-60, 65 * y, 950)),
            f"{S}KneeOut": (f"{s}_shank", (0, 0, 0)), f"{S}AnkleOut": (f"{s}_foot", (0, 0, 0)),
            f"{S}Heel": (f"{s}_foot", (-60, 0, -50)),
            f"{S}ToeOut": (f"{s}_foot", (140, 40 * y, -50)), f"{S}ToeIn": (f"{s}_foot", (140, -40 * y, -50)),
        }
    return places


def _qualisys_animation_places() -> dict[str, tuple[str, tuple[float, float, float]]]:
    # the hip centre is the mean of [X_IAS, X_IAS, SACR]: X_IAS = (3 hip - SACR) / 2
    places = {"TV2": ("trunk", (-80, 0, 1480)), "TV12": ("trunk", (-80, 0, 1200)),
              "SME": ("trunk", (100, 0, 1340)), "SACR": ("trunk", (-100, 0, 950))}
    for s, S, y in SIDES:
        places |= {
            f"{S}_SAE": (f"{s}_upper", (0, 0, 0)), f"{S}_HLE": (f"{s}_fore", (0, 0, 0)),
            f"{S}_RSP": (f"{s}_hand", (25, 0, 0)), f"{S}_USP": (f"{s}_hand", (-25, 0, 0)),
            f"{S}_IAS": ("trunk", (50, 142.5 * y, 950)),
            f"{S}_FLE": (f"{s}_shank", (0, 0, 0)), f"{S}_FAL": (f"{s}_foot", (0, 0, 0)),
            f"{S}_FCC": (f"{s}_foot", (-60, 0, -50)), f"{S}_FM2": (f"{s}_foot", (140, 0, -50)),
        }
    return places


def _proreflex_places() -> dict[str, tuple[str, tuple[float, float, float]]]:
    places = {"HEAD": ("trunk", (0, 0, 1750)), "STERNUM": ("trunk", (95, 0, 1380))}
    for s, S, _ in SIDES:
        places |= {f"{S}_SHOULDER": (f"{s}_upper", (0, 0, 0)), f"{S}_ELBOW": (f"{s}_fore", (0, 0, 0)),
                   f"{S}_WRIST": (f"{s}_hand", (0, 0, 0)), f"{S}_HIP": (f"{s}_thigh", (0, 0, 0)),
                   f"{S}_KNEE": (f"{s}_shank", (0, 0, 0)), f"{S}_ANKLE": (f"{s}_foot", (0, 0, 0))}
    return places


def _markers(q, places, rename=None, heading: float = 2.2, offset=(1500.0, -700.0, 0.0)) -> MarkerTable:
    """The marker set ``places`` on the skeleton posed by ``q``, facing ``heading`` (rad)
    in the lab, under the names ``rename`` gives."""
    seg = _segments(q)
    c, s = math.cos(heading), math.sin(heading)
    to_lab = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    names, columns = [], []
    for name, (segment, local) in places.items():
        origin, R = seg[segment]
        names.append((rename or {}).get(name, name))
        columns.append((origin + R @ np.asarray(local, dtype=float)) @ to_lab.T + np.asarray(offset))
    return MarkerTable(np.stack(columns, axis=1), names, 100.0)


#: Plug-in-Gait names as other marker sets spell the same landmarks.
CMU = {f"{S}{a}": f"{S}{b}" for S in "LR" for a, b in (("ASI", "FWT"), ("PSI", "BWT"))}
QUALISYS_SPORTS = {"C7": "CV7", "T10": "TV10", "CLAV": "SJN", "STRN": "SXS"} | {
    f"{S}{pig}": f"{S}_{cast}" for S in "LR" for pig, cast in (
        ("ASI", "IAS"), ("PSI", "IPS"), ("SHO", "SAE"), ("ELB", "HLE"), ("WRA", "RSP"), ("WRB", "USP"),
        ("KNE", "FLE"), ("ANK", "FAL"), ("HEE", "FCC"), ("TOE", "FM2"))}
FRENCH_UPPER = {"C7": "C7", "T10": "T8", "CLAV": "MAN", "STRN": "XYP"} | {
    f"{S}{pig}": f"{fr}{'G' if S == 'L' else 'D'}" for S in "LR" for pig, fr in (
        ("SHO", "AC"), ("ELB", "EL"), ("WRA", "PSR"), ("WRB", "PSU"))}
_UPPER = {"C7", "CLAV", "T10", "STRN"} | {f"{S}{m}" for S in "LR" for m in ("SHO", "ELB", "WRA", "WRB")}


def _with_sacrum(places: dict[str, tuple[str, tuple[float, float, float]]]) -> dict[str, tuple[str, tuple[float, float, float]]]:
    """Plug-in-Gait's other pelvis: one SACR marker instead of RPSI/LPSI, the ASIs where the
    SACR specs' hip centre, mean(ASI, ASI, SACR), is the skeleton's (hip at 95 mm lateral:
    ASI at 1.5 × that, SACR on the midline)."""
    out = {k: v for k, v in places.items() if not k.endswith("PSI")}
    for _, S, y in SIDES:
        out[f"{S}ASI"] = ("trunk", (50, 142.5 * y, 950))
    return out | {"SACR": ("trunk", (-100, 0, 950))}


_LOWER = {k for k in _plugin_gait_places() if k not in _UPPER}

CASES = {
    # name: (marker places, renaming, the spec find_spec must choose, joints it must give, still hinges)
    "plugin-gait": (_plugin_gait_places(), None, "plugin-gait", 18, ()),
    "cmu-41": (_plugin_gait_places(), CMU, "plugin-gait", 18, ()),
    "qualisys-sports": (_plugin_gait_places(), QUALISYS_SPORTS, "plugin-gait", 18, ()),
    "plugin-gait-upper": ({k: v for k, v in _plugin_gait_places().items() if k in _UPPER}, None,
                          "plugin-gait-upper", 8, ()),
    "french-isb-upper": ({k: v for k, v in _plugin_gait_places().items() if k in _UPPER}, FRENCH_UPPER,
                         "plugin-gait-upper", 8, ()),
    "plugin-gait-lower": ({k: v for k, v in _plugin_gait_places().items() if k in _LOWER}, None,
                          "plugin-gait-lower", 10, ()),
    "cmu-41-lower": ({k: v for k, v in _plugin_gait_places().items() if k in _LOWER}, CMU, "plugin-gait-lower", 10, ()),
    "plugin-gait-sacr": (_with_sacrum(_plugin_gait_places()), None, "plugin-gait-sacr", 18, ()),
    "plugin-gait-lower-sacr": ({k: v for k, v in _with_sacrum(_plugin_gait_places()).items() if k not in _UPPER}, None,
                               "plugin-gait-lower-sacr", 10, ()),
    "optitrack-baseline": (_optitrack_places(), None, "optitrack-baseline", 18, ()),
    "qualisys-animation": (_qualisys_animation_places(), None, "qualisys-animation", 18, ()),
    # proreflex14's elbows and knees are frontal/sagittal-plane angles: exact without Y/Z
    "proreflex14": (_proreflex_places(), None, "proreflex14", 12, ("shoulder_y", "shoulder_z", "hip_y", "hip_z")),
}


@pytest.mark.parametrize("case", list(CASES))
def test_each_marker_set_gets_its_spec_and_the_true_angles(case):
    places, rename, expected, n_joints, still = CASES[case]
    q = _motion(300, seed=len(case), still=still)
    table = _markers(q, places, rename)
    path = find_spec(table.names)
    assert path.stem == expected
    spec = load_spec(path, table.names)
    assert len(spec.joints) == n_joints
    df = compute_angles(table, spec)
    worst = {j: float(np.degrees(np.abs(df[j].to_numpy() - q[j])).max()) for j in spec.joint_names}
    assert max(worst.values()) <= 2.0, worst
    # and the test can fail: a hinge moved the other way is far off
    assert np.degrees(np.abs(df[spec.joint_names[0]] + q[spec.joint_names[0]])).max() > 20


def test_every_shipped_spec_is_tested_and_maps_the_arms_and_legs_its_body_part_has():
    assert {CASES[c][2] for c in CASES} == {p.stem for p in shipped_specs()}
    for p in shipped_specs():
        joints = set(load_spec(p).joint_names)
        if "lower" not in p.stem:
            assert {f"{s}_{j}" for s in "rl" for j in ("shoulder_x", "shoulder_y", "elbow_x")} <= joints, p.stem
        if "upper" not in p.stem:
            assert {f"{s}_{j}" for s in "rl" for j in ("hip_x", "hip_y", "knee_x")} <= joints, p.stem


def test_a_full_body_recording_with_both_pelvis_variants_gets_the_full_spec_with_the_spines():
    both = _plugin_gait_places() | {"SACR": ("trunk", (-100, 0, 950))}
    assert find_spec(_markers(_motion(3), both).names).stem == "plugin-gait"
    lower = {k: v for k, v in both.items() if k not in _UPPER}
    assert find_spec(_markers(_motion(3), lower).names).stem == "plugin-gait-lower"


def test_aliases_bind_to_the_recordings_names_and_are_reported():
    table = _markers(_motion(10), _plugin_gait_places(), CMU)
    spec = load_spec(SPECS_DIR / "plugin-gait.toml", table.names)
    assert spec.renamed == {"RASI": "RFWT", "RPSI": "RBWT", "LASI": "LFWT", "LPSI": "LBWT"}
    assert set(spec.markers) <= set(table.names)
    assert spec.to_dict()["aliases_used"]["LASI"] == "LFWT"
    # its own name wins over an alias
    assert "LASI" not in load_spec(SPECS_DIR / "plugin-gait.toml", [*table.names, "LASI"]).renamed


def test_dance_angles_on_a_cmu_recording_reports_the_aliases(tmp_path):
    write_markers(_markers(_motion(200), _plugin_gait_places(), CMU), tmp_path / "cmu.markers.parquet")
    res = angles_stage(tmp_path / "cmu.markers.parquet", rrd=False)
    spec = res.report["spec"]
    assert spec["name"] == "plugin-gait" and spec["aliases_used"]["RPSI"] == "RBWT"
    assert spec["joints"]["r_hip_x"]["segment"] == [["RFWT", "RBWT"], "RKNE"]
    assert len(read_angles(res.csv_path).columns) == 2 + 18 + 1  # time, step, joints, context


def test_a_marker_missing_under_every_name_names_its_aliases():
    names = [m for m in _markers(_motion(3), _plugin_gait_places(), QUALISYS_SPORTS).names if m != "L_IAS"]
    with pytest.raises(InputError, match=r"marker 'LASI' is not in the recording x\.c3d \(nor its aliases LFWT, L_IAS\)"):
        load_spec(SPECS_DIR / "plugin-gait.toml", names, "x.c3d")


def test_unknown_set_names_the_closest_spec_and_what_it_lacks():
    names = [m for m in _markers(_motion(3), _plugin_gait_places()).names if m not in ("LWRA", "RWRA", "LASI")]
    with pytest.raises(InputError) as err:
        find_spec(names, "x.c3d")
    msg = str(err.value)
    assert ("no shipped angle spec fits these markers; closest: plugin-gait-lower (lacks LASI), "
            "or plugin-gait (lacks RWRA, LWRA, LASI)") in msg
    lower = [m for m in _markers(_motion(3), _plugin_gait_places()).names if m not in _UPPER and m != "RKNE"]
    with pytest.raises(InputError, match=r"closest: plugin-gait-lower \(lacks RKNE\); write"):
        find_spec(lower, "x.c3d")


def test_two_subjects_ingested_whole_are_told_to_keep_one():
    names = _markers(_motion(3), _plugin_gait_places()).names
    with pytest.raises(InputError, match=r"belong to 2 subjects \(Ann, Bob\).*--subject NAME"):
        find_spec([f"{who}:{n}" for who in ("Bob", "Ann") for n in names], "x.c3d")


@pytest.mark.parametrize("text,problem", [
    ('[aliases]\nRSHX = ["A"]\n', "aliases.RSHX: 'RSHX' is not a marker of this spec"),
    ('[aliases]\nR_SHOULDER = ["L_ELBOW"]\n', "alias 'L_ELBOW' is itself a marker of this spec"),
    ('[aliases]\nR_SHOULDER = ["RSHO"]\nR_ELBOW = ["RSHO"]\n', "alias 'RSHO' is already an alias of 'R_SHOULDER'"),
    ('[aliases]\nR_SHOULDER = "RSHO"\n', "aliases.R_SHOULDER"),
])
def test_bad_aliases_name_file_and_key(tmp_path, text, problem):
    spec = (SPECS_DIR / "proreflex14.toml").read_text(encoding="utf-8")
    path = tmp_path / "my.toml"
    path.write_text(spec.replace("[frames.trunk]", text + "\n[frames.trunk]", 1), encoding="utf-8")
    with pytest.raises(InputError) as err:
        load_spec(path)
    assert str(path) in str(err.value) and problem in str(err.value)
    assert err.value.line is not None


# ---------------------------------------------------------------------------------------
# real captures
# ---------------------------------------------------------------------------------------
MARGIN_DEG = 25.0


def _check_plausible(table: MarkerTable, expected: str, bent: float = 60.0) -> dict[str, np.ndarray]:
    """Angles finite wherever the joint's markers are; hinges and x/y joints within the
    robot's range ± MARGIN_DEG; the internal rotations where the elbow/knee below is bent
    more than ``bent`` degrees (undefined when straight) within the human range in the
    robot's terms: -90 … 180 ± MARGIN_DEG for shoulder_z (the robot's zero is the forearm up
    with the arm out sideways, so a forearm pointing forward with the arm hanging is +90,
    the end of the robot's range), the robot's range ± MARGIN_DEG for hip_z."""
    spec = load_spec(find_spec(table.names), table.names)
    assert spec.name == expected
    df = compute_angles(table, spec)
    out = {}
    for rule in spec.joints:
        v = np.degrees(df[rule.joint].to_numpy())
        has = np.ones(table.n_frames, dtype=bool)
        axes = spec.frames[rule.frame].axes if rule.frame else ()
        for m in set(rule.markers).union(*(a.markers for a in axes)):
            has &= np.isfinite(table.marker(m)).all(axis=1)
        assert np.isfinite(v[has]).all() and np.isnan(v[~has]).all(), rule.joint
        lo, hi = np.degrees(joint(rule.joint).range)
        if rule.joint.endswith("_z"):
            below = "elbow_x" if "shoulder" in rule.joint else "knee_x"
            flexed = np.degrees(df[f"{rule.joint[0]}_{below}"].to_numpy()) > bent
            v = v[flexed & has]
            if "shoulder" in rule.joint:
                lo, hi = -90.0, 180.0
        else:
            v = v[has]
        assert (v >= lo - MARGIN_DEG).all() and (v <= hi + MARGIN_DEG).all(), (rule.joint, v.min(), v.max())
        out[rule.joint] = v
    return out


def test_tennis_serve_plugin_gait_angles_are_plausible(shared_data):
    got = _check_plausible(read_c3d(shared_data / "kinematics_tennis_serve.c3d"), "plugin-gait")
    assert len(got) == 18
    for s in "rl":  # a serve lifts the arms and bends knees and elbows
        assert got[f"{s}_shoulder_x"].max() > 0 and got[f"{s}_knee_x"].max() > 40 and got[f"{s}_elbow_x"].max() > 90


def test_qualisys_french_upper_body_capture_fits_plugin_gait_upper_through_aliases(shared_data):
    table = read_c3d(shared_data / "duplicate_labels.c3d")  # repeated labels merged by the reader
    got = _check_plausible(table, "plugin-gait-upper")
    assert all(len(v) > 50 for j, v in got.items() if not j.endswith("_z")), {j: len(v) for j, v in got.items()}


def test_vicon_gait_capture_gets_plugin_gait_lower_and_follows_vicons_own_model():
    """The real Nexus treadmill walk (Plug-in-Gait lower body with trunk and cluster
    markers) against the Plug-in-Gait model's own angles that Nexus wrote into the same
    file (POINT:ANGLES, read here with ezc3d). Flexion and dorsiflexion follow it (r ≥ 0.98,
    offsets of a few degrees: the hip centre here is mid(ASI, PSI), Plug-in-Gait's a
    regression from the leg length); the robot's hip_z (the shank about the thigh) is
    another angle than Plug-in-Gait's hip rotation and is not compared."""
    ezc3d = pytest.importorskip("ezc3d")
    table = read_c3d(NEXUS_GAIT)
    got = _check_plausible(table, "plugin-gait-lower")
    assert len(got) == 10
    df = compute_angles(table, load_spec(find_spec(table.names), table.names))
    c = ezc3d.c3d(str(NEXUS_GAIT))
    labels = list(c["parameters"]["POINT"]["LABELS"]["value"])
    model = c["data"]["points"]
    for S, s in (("R", "r"), ("L", "l")):
        for ours, theirs, axis, sign in (("hip_x", "HipAngles", 0, 1), ("hip_y", "HipAngles", 1, -1),
                                         ("knee_x", "KneeAngles", 0, 1), ("ankle_x", "AnkleAngles", 0, 1)):
            a = np.degrees(df[f"{s}_{ours}"].to_numpy())
            b = sign * model[axis, labels.index(f"{S}{theirs}")]
            r = np.corrcoef(a, b)[0, 1]
            offset = float(np.mean(a - b))
            assert r >= 0.98 and abs(offset) <= 6.0 and np.std(a - b) <= 4.0, (s, ours, r, offset)
            # and it can fail: the other side's angle is half a gait cycle away
            other = sign * model[axis, labels.index(f"{'L' if S == 'R' else 'R'}{theirs}")]
            assert np.corrcoef(a, other)[0, 1] < 0.5, (s, ours)


def test_optitrack_leg_clusters_get_no_spec_and_a_clear_message(shared_data):
    table = read_c3d(shared_data / "walkingOptiTrack.c3d")
    with pytest.raises(InputError, match=r"no shipped angle spec fits these markers; closest: \S+ \(lacks "):
        find_spec(table.names, "walkingOptiTrack.c3d")
