"""What an import loads: a memory knows no env, registration needs no env module, the public names are lazy."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

import sb3_memory
import sb3_memory.envs

PACKAGE_INIT = Path(sb3_memory.__file__)


def run_fresh(code: str) -> str:
    """Run ``code`` in a fresh interpreter (nothing imported yet) and return what it printed."""
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    return result.stdout


def loaded_after(statement: str, prefix: str = "sb3_memory") -> set[str]:
    """The modules under ``prefix`` in ``sys.modules`` after ``statement`` runs in a fresh interpreter."""
    printed = run_fresh(f"import sys\n{statement}\nprint(' '.join(sys.modules))")
    return {module for module in printed.split() if module == prefix or module.startswith(prefix + ".")}


def test_importing_the_memories_loads_no_env_task_or_wrapper() -> None:
    loaded = loaded_after("import sb3_memory.memory")
    assert "sb3_memory.memory.neural_map" in loaded
    assert not {m for m in loaded if m.startswith(("sb3_memory.envs", "sb3_memory.tasks", "sb3_memory.wrappers"))}, loaded


def test_importing_the_package_registers_the_envs_without_importing_them() -> None:
    out = run_fresh(
        "import sys, gymnasium as gym, sb3_memory\n"
        "print('sb3_memory.envs' in sys.modules, 'sb3_memory/GoalSearch-v0' in gym.registry)\n"
        "env = gym.make('sb3_memory/CueRecall-v0')\n"
        "print(type(env.unwrapped).__name__, env.reset(seed=0)[0].shape)"
    )
    assert out.split() == ["False", "True", "CueRecall", "(3,)"]


def test_gym_make_imports_the_package_from_a_module_prefixed_id() -> None:
    out = run_fresh(
        "import gymnasium as gym\nenv = gym.make('sb3_memory:sb3_memory/CueRecall-v0')\nprint(type(env.unwrapped).__name__)"
    )
    assert out.split() == ["CueRecall"]


def test_the_env_base_module_loads_no_env() -> None:
    loaded = loaded_after("import sb3_memory.envs.base")
    assert {m for m in loaded if m.startswith("sb3_memory.envs.")} == {"sb3_memory.envs.base"}, loaded


def test_a_public_name_imports_what_it_needs() -> None:
    loaded = loaded_after("from sb3_memory import MemoryPPO, MetaEpisode")
    assert {"sb3_memory.ppo", "sb3_memory.wrappers.meta_episode"} <= loaded
    assert "sb3_memory.envs.goal_search" not in loaded and "sb3_memory.cli" not in loaded


def type_checking_names(path: Path) -> set[str]:
    """The names that ``path`` imports under ``if TYPE_CHECKING:`` (what a type checker sees)."""
    names: set[str] = set()
    for node in ast.parse(path.read_text()).body:
        if isinstance(node, ast.If) and isinstance(node.test, ast.Name) and node.test.id == "TYPE_CHECKING":
            imports = [child for child in node.body if isinstance(child, ast.ImportFrom)]
            names |= {alias.asname or alias.name for child in imports for alias in child.names}
    return names


@pytest.mark.parametrize("package", [sb3_memory, sb3_memory.envs], ids=lambda p: p.__name__)
def test_all_dir_and_type_checking_imports_name_the_same_things(package: object) -> None:
    lazy = set(package._EXPORTS)  # type: ignore[attr-defined]
    public = set(package.__all__)  # type: ignore[attr-defined]
    eager = {"__version__"} if package is sb3_memory else {"ENV_IDS"}
    assert public == lazy | eager
    assert type_checking_names(Path(package.__file__)) == lazy  # type: ignore[attr-defined]
    assert public <= set(dir(package))
    for name in sorted(public):
        assert getattr(package, name) is not None, name
    with pytest.raises(AttributeError, match="no attribute 'NoSuchName'"):
        package.NoSuchName  # type: ignore[attr-defined]  # noqa: B018


def test_star_import_gives_every_public_name() -> None:
    namespace: dict[str, object] = {}
    exec("from sb3_memory import *", namespace)
    assert set(sb3_memory.__all__) <= set(namespace)


def test_the_package_exports_every_policy_of_the_alias_table() -> None:
    from sb3_memory.policies import POLICY_ALIASES

    assert set(POLICY_ALIASES) <= set(sb3_memory.__all__)
    for name, policy_class in POLICY_ALIASES.items():
        assert getattr(sb3_memory, name) is policy_class
