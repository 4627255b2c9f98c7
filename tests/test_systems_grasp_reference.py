"""Tests of the GraspReference LeafSystem (y_r from measured object features, eqs. 2.32-2.33)."""
import numpy as np
import pytest

from vfdrake.camera import make_K, project_points
from vfdrake.geometry import make_pose, rotation_from_rotvec
from vfdrake.systems.grasp_reference import GraspReference
from vfdrake.vision.bench import look_at_pose

K = make_K(850.0, 850.0, 159.5, 119.5)
OBJECT_XY = np.array([[-0.05, -0.03], [0.05, -0.03], [0.05, 0.03], [-0.05, 0.03], [0.0, 0.01]])
GRIPPER_XY = np.array([[-0.03, 0.06], [0.03, 0.06], [0.03, 0.1], [-0.03, 0.1]])
X_WO = make_pose(rotation_from_rotvec([np.pi + 0.2, 0.1, 0.3]), [0.02, -0.01, 0.0])
CAMERAS = [look_at_pose([x, -0.3, 2.0], [0, 0, 0], up_W=(0, 1, 0)) for x in (-0.35, 0.35)]


def image_points(points_O):
    points_O = np.column_stack([points_O, np.zeros(len(points_O))]) if points_O.shape[1] == 2 else points_O
    p_W = points_O @ X_WO[:3, :3].T + X_WO[:3, 3]
    return [project_points(K, X_WC, p_W) for X_WC in CAMERAS]


def evaluate(system, positions, valid=None):
    context = system.CreateDefaultContext()
    system.GetInputPort("object_feature_positions").FixValue(context, np.concatenate(positions).ravel())
    if valid is not None:
        system.GetInputPort("object_feature_valid").FixValue(context, np.asarray(valid, float))
    y_r = system.GetOutputPort("grasp_reference").Eval(context).reshape(2, -1, 2)
    return y_r, system.GetOutputPort("grasp_reference_valid").Eval(context)


def test_planar_grasp_reference_in_both_cameras():
    system = GraspReference(OBJECT_XY, GRIPPER_XY)
    y_r, valid = evaluate(system, image_points(OBJECT_XY))
    assert valid.tolist() == [1.0, 1.0]
    assert np.allclose(y_r, np.stack(image_points(GRIPPER_XY)), atol=1e-8)
    assert system.GetOutputPort("grasp_reference").size() == 16


def test_pose_method_for_gripper_points_off_the_object_plane():
    gripper_3d = np.column_stack([GRIPPER_XY, np.full(4, -0.02)])
    with pytest.raises(ValueError, match="method='pose'"):
        GraspReference(OBJECT_XY, gripper_3d)
    system = GraspReference(OBJECT_XY, gripper_3d, K=[K, K])
    y_r, valid = evaluate(system, image_points(OBJECT_XY))
    assert valid.tolist() == [1.0, 1.0]
    assert np.allclose(y_r, np.stack(image_points(gripper_3d)), atol=1e-6)


def test_missing_and_degenerate_features_invalidate_only_that_camera():
    system = GraspReference(OBJECT_XY, GRIPPER_XY)
    positions = image_points(OBJECT_XY)
    truth = np.stack(image_points(GRIPPER_XY))
    # Camera 1: one point flagged invalid (4 left: fine); camera 2: two flagged, one NaN (2 left).
    valid = np.ones(10)
    valid[2] = 0
    valid[5 + 0] = valid[5 + 4] = 0
    positions[1][1] = np.nan
    y_r, ok = evaluate(system, positions, valid)
    assert ok.tolist() == [1.0, 0.0]
    assert np.allclose(y_r[0], truth[0], atol=1e-8) and np.isnan(y_r[1]).all()
    # Collinear measurements (e.g. a corrupted detection) -> invalid, no exception.
    collinear = [np.column_stack([np.arange(5) * 10.0, np.full(5, 50.0)]), positions[0]]
    y_r, ok = evaluate(system, collinear)
    assert ok.tolist() == [0.0, 1.0] and np.isnan(y_r[0]).all()


def test_configuration_errors():
    with pytest.raises(ValueError, match="N >= 4"):
        GraspReference(OBJECT_XY[:3], GRIPPER_XY)
    with pytest.raises(ValueError, match="z = 0"):
        GraspReference(np.column_stack([OBJECT_XY, np.ones(5)]), GRIPPER_XY)
    with pytest.raises(ValueError, match="K for each"):
        GraspReference(OBJECT_XY, GRIPPER_XY, method="pose")


def test_an_injected_specification_error_moves_every_point_by_its_length():
    exact, _ = evaluate(GraspReference(OBJECT_XY, GRIPPER_XY), image_points(OBJECT_XY))
    y_r, valid = evaluate(GraspReference(OBJECT_XY, GRIPPER_XY, specification_error_px=1.7), image_points(OBJECT_XY))
    assert valid.tolist() == [1.0, 1.0]
    np.testing.assert_allclose(np.linalg.norm(y_r - exact, axis=-1), 1.7, atol=1e-9)
    again, _ = evaluate(GraspReference(OBJECT_XY, GRIPPER_XY, specification_error_px=1.7), image_points(OBJECT_XY))
    np.testing.assert_array_equal(again, y_r)
