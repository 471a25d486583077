"""Effects: named, maskable blocks of the calibration parameter vector.

Every effect is small and linear in its own parameters, of one of two kinds:

* ``joint`` effects change the joint angles: ``dq(pose) = A(pose) x`` with ``A`` of shape
  (N, n_joints, n_params) (joint offsets, compliance under gravity, transmission harmonics,
  backlash);
* ``frame`` effects add an error twist to the frame after each joint ("Reduced Error Model for
  Learning-based Calibration of Serial Manipulators", eq. 3-5): ``e_i(pose) = G_i(pose) x`` with
  ``G`` of shape (N, n_joints, 6, n_params) (geometry: constant; thermal growth: proportional to the
  temperature change).

Registration (tracker-from-base per station) and the tool (reflector offset) are handled by
:mod:`manipcal.arm.model`, which stacks every effect into one model and one Jacobian. An effect is
configured on data once (``prepare``), then is a plain immutable description that serialises to
JSON and predicts new poses.
"""
from .effect import Effect, PoseSet, effect_from_json
from .error_frames import ErrorFrames, JointOffset, error_frame_names, ERROR_FRAME_COMPONENTS
from .compliance import Compliance
from .transmission import Transmission
from .backlash import Backlash
from .thermal import Thermal
from .ripple import Ripple
from . import platform, wheels  # noqa: F401  (register the wheels' and the platform's effects)

__all__ = [
    "Effect", "PoseSet", "effect_from_json", "ErrorFrames", "JointOffset", "error_frame_names",
    "ERROR_FRAME_COMPONENTS", "Compliance", "Transmission", "Backlash", "Thermal", "Ripple",
]
