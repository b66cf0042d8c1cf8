"""``import safetyfilter`` is light (no Pinocchio, matplotlib, QP solver, scipy or harness), Pinocchio loads
when a Manipulator is used (the harness and its Cartesian scenarios never load it), and every 0.1 import path
and top-level name still resolves to the object that now lives in its subpackage."""

import importlib
import subprocess
import sys

import pytest

import safetyfilter as sf

HEAVY = ("pinocchio", "matplotlib", "proxsuite", "osqp", "qpsolvers", "cvxpy", "clarabel", "piqp", "highspy",
         "scipy", "safetyfilter.harness", "rich")


def loaded_after(code: str) -> set[str]:
    """The heavy modules in ``sys.modules`` of a fresh interpreter after running ``code`` (which may print)."""
    probe = f"{code}\nimport sys\nprint('loaded:', *(m for m in {HEAVY!r} if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True)
    last = out.stdout.splitlines()[-1].split()
    assert last[0] == "loaded:", out.stdout
    return set(last[1:])


def test_import_loads_no_robot_model_plotting_solver_or_harness():
    assert loaded_after("import safetyfilter") == set()


def test_a_filter_on_the_cartesian_system_needs_no_solver_but_the_default():
    code = ("import numpy as np, safetyfilter as sf\n"
            "f = sf.SafetyFilter([sf.CartesianBox([-1, -1, -1], [1, 1, 1], -18.0)], "
            "law=sf.make_law('reduced', dt=1e-3), backend=sf.backend('qp:daqp'))\n"
            "state = sf.CartesianState(position=[0.99, 0, 0], velocity=[1.0, 0, 0])\n"
            "assert f.step(state, np.zeros(6)).status is not sf.Status.OK")
    assert loaded_after(code) <= {"scipy"}  # the analytic fallback's LAPACK: daqp is not in HEAVY


def test_pinocchio_loads_when_a_manipulator_is_used():
    assert "pinocchio" in loaded_after("import safetyfilter as sf\nsf.Manipulator")
    assert "pinocchio" not in loaded_after("import safetyfilter as sf\nsf.JointState([0.0, 1.0])")


# --- the harness: Pinocchio only for a manipulator scenario (issue 13) --------------------------------------

ROBOT_OR_PLOTS = {"pinocchio", "matplotlib"}


def test_the_harness_and_its_scenario_registry_load_no_pinocchio():
    code = ("import safetyfilter as sf, safetyfilter.harness, safetyfilter.harness.scenarios\n"
            "import safetyfilter.harness.control, safetyfilter.harness.nominal, safetyfilter.harness.plants\n"
            "import safetyfilter.control, safetyfilter.scenarios.panda\n"  # the 0.1 paths too
            "for name in sf.scenarios.names():\n"
            "    sf.scenarios.available(name), sf.scenarios.describe(name), sf.scenarios.summary(name)\n"
            "    sf.scenarios.registry.option_names(name)\n"
            "assert 'panda-box' in sf.scenarios.names()")
    assert loaded_after(code).isdisjoint(ROBOT_OR_PLOTS)


def test_building_simulating_and_evaluating_a_cartesian_scenario_load_no_pinocchio():
    code = ("import safetyfilter as sf\n"
            "for name in ('paper-sim', 'paper-exp', 'corner', 'overconstrained', 'saturation'):\n"
            "    sf.evaluate(sf.simulate(sf.scenarios.get(name, duration=0.01), 'reduced'))\n"
            "sc = sf.scenarios.get('paper-exp', duration=0.01, delay=1, noise=1e-3, model_error=0.2)\n"
            "sf.evaluate(sf.simulate(sc, 'discrete', 'qp:daqp'))")
    assert loaded_after(code).isdisjoint(ROBOT_OR_PLOTS)


@pytest.mark.slow
def test_the_cli_on_cartesian_scenarios_loads_no_pinocchio():
    code = ("from safetyfilter.harness import bench\n"
            "from safetyfilter.harness.cli import main\n"
            "bench.run_cell('paper-exp', 'reduced', 'analytic', {'duration': 0.01, 'model_error': 0.1})\n"
            "assert main(['list']) == 0\n"
            "assert main(['run', 'paper-sim', '--duration', '0.01', '--format', 'json']) == 0\n"
            "assert main(['bench', '--scenario', 'paper-sim', '--scenario', 'corner', '--law', 'reduced', "
            "'--backend', 'analytic', '--duration', '0.01', '--episodes', '2', '--model-error', '0.1']) == 0")
    assert loaded_after(code).isdisjoint(ROBOT_OR_PLOTS)


@pytest.mark.skipif(not sf.scenarios.available("panda-box")[0], reason="needs the robots extra")
def test_building_a_panda_scenario_loads_pinocchio():
    assert "pinocchio" in loaded_after("import safetyfilter as sf\nsf.scenarios.get('panda-box', duration=0.01)")
    assert "pinocchio" in loaded_after("import safetyfilter.harness as h\nh.JointSpaceNominal")
    assert "pinocchio" in loaded_after("from safetyfilter.harness.plants import ComputedTorquePlant")


def test_the_joint_space_classes_are_the_same_object_wherever_they_are_imported_from():
    import safetyfilter.harness as harness
    from safetyfilter.harness import control, nominal, plants
    from safetyfilter.harness.nominal.joint_space import JointSpaceNominal
    from safetyfilter.harness.plants.computed_torque import ComputedTorquePlant

    for namespace in (sf, harness, control, nominal):
        assert namespace.JointSpaceNominal is JointSpaceNominal
        assert "JointSpaceNominal" in dir(namespace)
    for namespace in (sf, harness, control, plants):
        assert namespace.ComputedTorquePlant is ComputedTorquePlant
        assert "ComputedTorquePlant" in dir(namespace)
    for namespace in (harness, control, nominal, plants):
        for name in namespace.__all__:
            assert getattr(namespace, name) is not None, (namespace.__name__, name)
        with pytest.raises(AttributeError, match="no attribute 'nope'"):
            namespace.nope  # noqa: B018


def test_the_top_level_is_what_a_user_of_the_filter_needs():
    assert 20 <= len(sf.__all__) <= 37  # 34 + the whole-arm rows (BodySpheres, ArmClearance, SelfClearance)
    for name in sf.__all__:
        assert getattr(sf, name) is not None
    assert not any(name in sf.__all__ for name in ("simulate", "evaluate", "scenarios", "control", "harness"))


OLD_TOP_LEVEL = (
    "LAW_NAMES AnalyticBackend Backend BrakingCapacity CartesianBox CartesianState CartesianSystem "
    "ChatteringReduction ComputedTorquePlant ConfigurationError Constraint ConstraintSet CvxpyBackend "
    "DiscreteInvarianceLaw FilterResult FrameKinematics FunctionConstraint HalfSpace InvarianceLaw "
    "JointPositionLimits JointSpaceNominal JointState JointVelocityLimits Law LawResult Manipulator "
    "OrientationCone Problem QPBackend SafetyFilter SafetyFilterError SolverNotInstalledError Sphere StateError "
    "Status Trajectory __version__ backend backend_names braking_capacity control evaluate invariance_function "
    "joint_limits make_law metrics plotting scenarios simulate stopping_distance stopping_distance_inverse"
).split()


@pytest.mark.parametrize("name", OLD_TOP_LEVEL)
def test_every_old_top_level_name_still_resolves(name):
    assert getattr(sf, name) is not None


@pytest.mark.parametrize(("old", "new", "attr"), [
    ("safetyfilter.sim", "safetyfilter.harness.simulation", "simulate"),
    ("safetyfilter.metrics", "safetyfilter.harness.metrics", "evaluate"),
    ("safetyfilter.bench", "safetyfilter.harness.bench", "run_cell"),
    ("safetyfilter.report", "safetyfilter.harness.report", "to_json"),
    ("safetyfilter.suites", "safetyfilter.harness.suites", "SUITES"),
    ("safetyfilter.cli", "safetyfilter.harness.cli", "main"),
    ("safetyfilter.control", "safetyfilter.harness.control", "Plant"),
    ("safetyfilter.control.plant", "safetyfilter.harness.plants.base", "Plant"),
    ("safetyfilter.control.pd", "safetyfilter.harness.plants.double_integrator", "PDDoubleIntegrator"),
    ("safetyfilter.control.computed_torque", "safetyfilter.harness.plants.computed_torque", "ComputedTorquePlant"),
    ("safetyfilter.control.nominal", "safetyfilter.harness.nominal.base", "Nominal"),
    ("safetyfilter.control.admittance", "safetyfilter.harness.nominal.admittance", "CartesianAdmittance"),
    ("safetyfilter.control.joint_nominal", "safetyfilter.harness.nominal.joint_space", "JointSpaceNominal"),
    ("safetyfilter.control.reference", "safetyfilter.harness.nominal.references", "FixedPose"),
    ("safetyfilter.control.wrench", "safetyfilter.harness.wrenches", "RandomPushes"),
    ("safetyfilter.scenarios", "safetyfilter.harness.scenarios", "get"),
    ("safetyfilter.scenarios.paper", "safetyfilter.harness.scenarios.paper", "TABLE_I"),
    ("safetyfilter.scenarios.base", "safetyfilter.harness.scenarios.base", "Scenario"),
])
def test_old_module_paths_are_the_new_modules(old, new, attr):
    # the same module object: no second copy of a class, and patching one path patches the other
    assert importlib.import_module(old) is importlib.import_module(new)
    assert getattr(importlib.import_module(old), attr) is getattr(importlib.import_module(new), attr)
    assert importlib.import_module(new).__spec__.name == new


def test_from_old_package_import_submodule():
    from safetyfilter.control import plant
    from safetyfilter.scenarios import paper

    assert plant is importlib.import_module("safetyfilter.harness.plants.base")
    assert paper is importlib.import_module("safetyfilter.harness.scenarios.paper")


OLD_LAWS = ("LawResult invariance_function Law InvarianceLaw ChatteringReduction DiscreteInvarianceLaw "
            "stopping_distance stopping_distance_inverse LAW_NAMES LAW_DESCRIPTIONS LAW_OPTIONS make_law "
            "RECOVERY_STEPS RECOVERY_STALL_TIME VIOLATION_TOL").split()
"""The public names of the 0.1 ``laws`` module (its private kernels are not a promise)."""


@pytest.mark.parametrize("name", OLD_LAWS)
def test_every_name_of_the_old_laws_module_is_in_the_laws_package(name):
    import safetyfilter.laws as laws

    assert getattr(laws, name) is not None


def test_backends_do_not_import_the_laws():
    # backends take LawResult, Problem and Status from the neutral safetyfilter.problem
    import ast
    import pathlib

    import safetyfilter.backends

    for path in pathlib.Path(safetyfilter.backends.__file__).parent.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom):
                module = "." * node.level + (node.module or "")
                assert module.lstrip(".").split(".")[0] != "laws" and "safetyfilter.laws" not in module, path.name
            elif isinstance(node, ast.Import):
                assert not any(a.name.startswith("safetyfilter.laws") for a in node.names), path.name
