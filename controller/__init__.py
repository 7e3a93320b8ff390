"""The paper's mathematics: basis, adaptive law eq. (16)-(18), theta* design, robustness figures.

``AdaptiveController`` is the closed loop of eq. (18); ``FixedController`` the
non-adaptive filter of Sec. III-A with theta* of eq. (7).
"""

from cosim.controller.adaptive import AdaptiveController
from cosim.controller.design import FixedController

__all__ = ["AdaptiveController", "FixedController"]
