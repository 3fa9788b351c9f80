"""The architecture's one-way dependencies: tools -> training -> algos, envs."""

import subprocess
import sys

import pytest


def imported_after(statement: str) -> set[str]:
    code = f"import sys; {statement}; print(' '.join(sorted({{m.split('.')[0] for m in sys.modules}})))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    return set(out.split())


@pytest.mark.parametrize("statement, forbidden", [
    ("import demaddpg.envs", {"pettingzoo", "gymnasium", "matplotlib"}),
    ("import demaddpg.algos", {"pettingzoo", "gymnasium", "matplotlib", "tensorboardX"}),
    ("import demaddpg.training", {"pettingzoo", "gymnasium"}),
])
def test_core_packages_do_not_import_the_boundary_libraries(statement, forbidden):
    assert not imported_after(statement) & forbidden


def test_algos_and_envs_do_not_import_training_or_tools():
    code = ("import sys, demaddpg.algos, demaddpg.envs; "
            "print([m for m in sys.modules if m.startswith(('demaddpg.training', 'demaddpg.tools'))])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
