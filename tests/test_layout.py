"""The architecture's one-way dependencies: tools -> training -> algos, envs."""

import json
import subprocess
import sys

# Each package, imported after the ones before it in one fresh interpreter (one start instead of one per
# package): what is loaded by then must hold none of its boundary libraries, so a library that an earlier
# package pulled in is charged to the later ones too (each later package imports the earlier ones anyway).
FORBIDDEN = {
    "demaddpg.envs": {"pettingzoo", "gymnasium", "matplotlib"},
    "demaddpg.algos": {"pettingzoo", "gymnasium", "matplotlib", "tensorboardX"},
    "demaddpg.training": {"pettingzoo", "gymnasium"},
}
CODE = """import importlib, json, sys
loaded = {}
for name in sys.argv[1:]:
    importlib.import_module(name)
    loaded[name] = sorted(m for m in sys.modules)
print(json.dumps(loaded))"""


def test_core_packages_load_no_boundary_library_and_envs_algos_nothing_above_them():
    out = subprocess.run([sys.executable, "-c", CODE, *FORBIDDEN], capture_output=True, text=True, check=True).stdout
    loaded = json.loads(out)
    for package, forbidden in FORBIDDEN.items():
        assert not {m.split(".")[0] for m in loaded[package]} & forbidden, package
    above = [m for m in loaded["demaddpg.algos"] if m.startswith(("demaddpg.training", "demaddpg.tools"))]
    assert above == []  # envs and algos (both imported by then) reach neither training nor tools
