"""LIDAR simulation: sensor models (beam tables), Embree ray casting, and scan simulation."""

from voxbench.sim.lidar import Scan, simulate_scan
from voxbench.sim.raycast import Hits, RayCaster, SceneHits, SceneRaycaster
from voxbench.sim.sensors import LIDAR_PRESETS, LidarModel

__all__ = ["LIDAR_PRESETS", "Hits", "LidarModel", "RayCaster", "Scan", "SceneHits", "SceneRaycaster", "simulate_scan"]
