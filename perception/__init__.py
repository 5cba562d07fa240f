"""Perception for the MuJoCo sensor: camera model, back-projection, detection, noise.

Pure numpy functions (no MuJoCo, no OpenGL): a depth image, a segmentation
image, the camera intrinsics and the camera pose go in; one planar centre per
visible landmark comes out. ``sim.mujoco`` renders the images and calls these.
"""

from perception.camera import CameraPose, Intrinsics, backproject, intrinsics_from_fovy, project
from perception.detection import Detection, DetectionConfig, detect_landmarks, planar_centre
from perception.measurement_model import MeasurementModel, fit_measurement_model
from perception.noise import DepthNoise, add_depth_noise

__all__ = [
    "CameraPose",
    "Detection",
    "DetectionConfig",
    "DepthNoise",
    "Intrinsics",
    "MeasurementModel",
    "add_depth_noise",
    "backproject",
    "detect_landmarks",
    "fit_measurement_model",
    "intrinsics_from_fovy",
    "planar_centre",
    "project",
]
