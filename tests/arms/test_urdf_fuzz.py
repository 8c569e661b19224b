"""A URDF corrupted at random (an attribute set to a wrong value, an element dropped or
repeated, a loop added, the file cut short or a stray character in it) is read as an arm or
refused with one line, in bounded time, never a foreign exception or a warning; an arm it reads
has finite probe positions and survives its own calibrated.urdf (issue 27 item 4, fuzzed).

The mutations come from seeded generators (the same cases on every run); the default tier runs
800, the slow tier 5200 more (6000 passed on 2026-12-24, 38 s on the 2-core machine).
"""

from __future__ import annotations

import random
import time
import warnings
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from bayesarm import DataError, calibrated_urdf, read_urdf_arm

PANDA = Path(__file__).parents[1] / "data" / "urdf" / "panda.urdf"
CHAIN = ("panda_link0", "panda_hand")
FREE = ("tool.x", "panda_joint2.x", "panda_joint4.roll")
#: Values an attribute is set to: empty, words, non-finite and huge numbers, wrong counts,
#: other links' names, every joint type.
VALUES = (
    *("", "x", "nan", "inf", "-inf", "1e400", "  ", "-1", "1,2,3", "0.1 nan 0"),
    *("1 2", "1 2 3 4", "0 0 0", "0 0 1", "2 0 0", "1e300 0 0", "1e-300 0 0"),
    *("panda_link3", "panda_link0", "panda_hand", "nowhere"),
    *("floating", "planar", "prismatic", "continuous", "fixed", "revolute"),
)
STRAYS = ("\x00", "<<", "&bad;", "]]>", "\u00e9", "<!--", '"')


def _mutated(seed: int) -> tuple[str, str]:
    """The Panda's URDF with one random corruption, and what it was."""
    rng = random.Random(seed)
    text = PANDA.read_text()
    root = ET.fromstring(text)
    elements = list(root.iter())
    op = rng.choice(
        ("attribute", "attribute", "attribute", "drop", "repeat", "loop", "cut", "stray")
    )
    if op == "attribute":
        element = rng.choice([e for e in elements if e.attrib])
        key = rng.choice(sorted(element.attrib))
        element.set(key, rng.choice(VALUES))
        what = f"<{element.tag} {key}={element.get(key)!r}>"
    elif op == "drop":
        parent = rng.choice([e for e in elements if len(e)])
        child = rng.choice(list(parent))
        parent.remove(child)
        what = f"<{child.tag} {child.get('name', '')}> dropped"
    elif op == "repeat":
        element = rng.choice([e for e in root if e.tag in ("joint", "link")])
        root.append(ET.fromstring(ET.tostring(element)))
        what = f"<{element.tag} {element.get('name')}> twice"
    elif op == "loop":
        joint = rng.choice([e for e in root if e.tag == "joint"])
        back = ET.SubElement(root, "joint", {"name": "loop", "type": "revolute"})
        ET.SubElement(back, "parent", {"link": joint.find("child").get("link")})
        ET.SubElement(back, "child", {"link": joint.find("parent").get("link")})
        ET.SubElement(back, "limit", {"lower": "-1", "upper": "1", "effort": "1", "velocity": "1"})
        what = f"a loop over {joint.get('name')}"
    if op == "cut":
        return text[: rng.randrange(len(text))], "cut short"
    if op == "stray":
        i = rng.randrange(len(text))
        stray = rng.choice(STRAYS)
        return text[:i] + stray + text[i:], f"{stray!r} at {i}"
    return ET.tostring(root, encoding="unicode"), what


def _check(seed: int, tmp_path: Path) -> None:
    text, what = _mutated(seed)
    path = tmp_path / "robot.urdf"
    path.write_text(text, encoding="utf-8")
    start = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # an overflow warning is a case not handled
        try:
            arm = read_urdf_arm(str(path), *CHAIN, free=FREE)
        except DataError as error:
            assert "\n" not in str(error), f"{what}: a message of several lines: {error}"
            assert path.name in str(error), f"{what}: the message does not name the file: {error}"
            return
        finally:
            assert time.perf_counter() - start < 10, f"{what}: took over 10 s"
        readings = np.zeros((2, arm.num_joints))
        positions = np.asarray(arm.positions(np.zeros(arm.num_free), readings))
        assert np.all(np.isfinite(positions)), what
        again = tmp_path / "calibrated.urdf"
        again.write_bytes(calibrated_urdf(arm))
        reread = read_urdf_arm(str(again), *CHAIN, free=FREE)
        back = np.asarray(reread.positions(np.zeros(reread.num_free), readings))
        np.testing.assert_allclose(back, positions, atol=1e-9, err_msg=what)


@pytest.mark.parametrize("block", range(8))
def test_a_corrupted_urdf_is_an_arm_or_one_line(tmp_path, block):
    for seed in range(100 * block, 100 * (block + 1)):
        _check(seed, tmp_path)


@pytest.mark.slow
@pytest.mark.parametrize("block", range(8, 60))
def test_a_corrupted_urdf_is_an_arm_or_one_line_more_cases(tmp_path, block):
    for seed in range(100 * block, 100 * (block + 1)):
        _check(seed, tmp_path)
