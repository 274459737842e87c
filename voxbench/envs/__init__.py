"""Gymnasium environments of voxbench, registered under the ``voxbench`` namespace on import.

- ``voxbench/VoxelRegistration-v0``: one voxel task per episode, one step: estimate its
  translation (:class:`~voxbench.envs.voxel_registration.VoxelRegistrationEnv`).
- ``voxbench/ScanRegistration-v0``: one scene sequence per episode, one scan pair per step:
  choose the voxels to keep for the scan-level solve
  (:class:`~voxbench.envs.scan_registration.ScanRegistrationEnv`).

Both need ``dataset=`` (an id or a path; VoxelRegistration also takes ``recipe=``)::

    import gymnasium as gym
    import voxbench.envs  # registers the environments
    env = gym.make("voxbench/VoxelRegistration-v0", dataset="voxbench/objects-v0", split="test")
"""

from __future__ import annotations

import gymnasium as gym

__all__ = ["ENV_IDS", "register_envs", "VoxelRegistrationEnv", "ScanRegistrationEnv"]

#: Registered id -> (string entry point, JSON-serialisable default kwargs).
ENV_SPECS: dict[str, tuple[str, dict]] = {
    "voxbench/VoxelRegistration-v0": (
        "voxbench.envs.voxel_registration:VoxelRegistrationEnv",
        {"split": "test", "action_scale": None, "point_bound_m": None},
    ),
    "voxbench/ScanRegistration-v0": (
        "voxbench.envs.scan_registration:ScanRegistrationEnv",
        {"split": "test", "max_voxels": None, "action_type": "mask", "threshold": 0.5},
    ),
}
ENV_IDS: tuple[str, ...] = tuple(ENV_SPECS)


def register_envs() -> tuple[str, ...]:
    """Register the voxbench environments with gymnasium; calling it again changes nothing.

    Returns the registered ids. An id already in ``gymnasium.registry`` is left as it is
    (re-registering would replace its spec and warn).
    """
    for env_id, (entry_point, kwargs) in ENV_SPECS.items():
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=entry_point, kwargs=dict(kwargs), max_episode_steps=None)
    return ENV_IDS


def __getattr__(name: str):
    # the env classes load on first use, so `import voxbench.envs` stays light
    if name == "VoxelRegistrationEnv":
        from voxbench.envs.voxel_registration import VoxelRegistrationEnv

        return VoxelRegistrationEnv
    if name == "ScanRegistrationEnv":
        from voxbench.envs.scan_registration import ScanRegistrationEnv

        return ScanRegistrationEnv
    raise AttributeError(f"module 'voxbench.envs' has no attribute {name!r}")


register_envs()
