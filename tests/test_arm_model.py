"""arm_model.py: the plant's arm with a kinematic error, against the closed-form kinematics."""
import numpy as np
import pytest
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant

from vfdrake.arm_model import arm_model_with_error
from vfdrake.kinematics import ArmKinematics
from vfdrake.scenario import resolve_model_path

URDF = resolve_model_path("irb2000/irb2000.urdf")


def plant_flange_pose(text, q):
    plant = MultibodyPlant(0.0)
    model = Parser(plant).AddModelsFromString(text, "urdf")[0]
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("base_link", model))
    plant.Finalize()
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, model, q)
    return plant.GetFrameByName("flange", model).CalcPoseInWorld(context).GetAsMatrix4()


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_link_length_and_zero_errors_are_the_closed_form_arm_with_those_errors(seed):
    rng = np.random.default_rng(seed)
    lengths = rng.uniform(-2e-3, 2e-3, 5)
    offsets = rng.uniform(-0.1, 0.1, 6)
    q = rng.uniform(-1.0, 1.0, 6)
    nominal = ArmKinematics()
    erred = ArmKinematics(*(np.array([nominal.d1, nominal.a2, nominal.a3, nominal.d4, nominal.d6]) + lengths))
    X_plant = plant_flange_pose(arm_model_with_error(URDF, lengths, offsets), q)
    X_expected = erred.fk(q + np.radians(offsets))
    assert np.allclose(X_plant, X_expected, atol=1e-12), np.abs(X_plant - X_expected).max()
    miss = np.linalg.norm(X_plant[:3, 3] - nominal.fk(q)[:3, 3])
    assert 1e-4 < miss < 1e-2, f"the nominal model misses the plant's flange by {miss * 1000:.2f} mm"


def test_no_error_is_the_nominal_arm():
    q = np.radians([10.0, 20.0, -15.0, 30.0, 40.0, -50.0])
    X = plant_flange_pose(arm_model_with_error(URDF), q)
    assert np.allclose(X, ArmKinematics().fk(q), atol=1e-12)
