"""solve/ and track/ use only the public API of model/ and camera/ (issue 14), and the model's
kinematic-tree views are what its kinematics use."""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "monotrack"


def _private_reads(path: Path) -> list[str]:
    """``model._x`` / ``camera._x`` / ``self.model._x`` / ``self.camera._x`` in a file."""
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Attribute) and node.attr.startswith("_") \
                and not node.attr.startswith("__"):
            v = node.value
            name = (v.id if isinstance(v, ast.Name) else
                    v.attr if isinstance(v, ast.Attribute) else None)
            if name in ("model", "camera"):
                out.append(f"{path.relative_to(SRC)}:{node.lineno}: {name}.{node.attr}")
    return out


@pytest.mark.parametrize("package", ["solve", "track", "init", "bike"])
def test_no_private_model_or_camera_reads(package):
    found = [r for f in sorted((SRC / package).glob("*.py")) for r in _private_reads(f)]
    assert found == []


def test_the_tree_views_are_read_only_and_consistent(leg_model):
    m = leg_model
    order = m.topological_order
    parents = m.parent_indices
    assert sorted(order) == list(range(len(m.part_names)))
    for i in order:   # a parent comes before its children
        assert parents[i] < 0 or order.index(parents[i]) < order.index(i)
    with pytest.raises(ValueError):
        parents[0] = 3
    moves = m.dof_moves
    with pytest.raises(ValueError):
        moves[0, 0] = True
    # a DOF moves a part iff it is on the part's chain to the root
    for i in range(len(m.part_names)):
        chain, j = set(), i
        while j >= 0:
            chain |= set(m.part_dofs[j])
            j = parents[j]
        assert set(np.flatnonzero(moves[i])) == chain
    assert dict(m.part_indices) == {n: i for i, n in enumerate(m.part_names)}
    with pytest.raises(TypeError):
        m.part_indices["x"] = 1
    q = np.array([0.3, 0.1, -0.2])
    T = np.eye(4)
    T[2, 3] = 2.0
    np.testing.assert_array_equal(m.kinematics_unchecked(T, q).cam_T_parts,
                                  m.kinematics(T, q).cam_T_parts)
    with pytest.raises(ValueError, match="dofs"):
        m.check_dofs([0.1])
