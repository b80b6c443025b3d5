"""fjr_drake: robust backstepping H-infinity control of flexible-joint arms, on Drake."""

from fjr_drake.params import ArmParams
from fjr_drake.plant import FlexibleJointArm, FlexibleJointArm_

__all__ = ["ArmParams", "FlexibleJointArm", "FlexibleJointArm_"]
__version__ = "0.1.0"
