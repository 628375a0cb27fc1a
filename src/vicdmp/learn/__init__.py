"""Learning the skill: time alignment, quaternion log map, GMM-GMR, stiffness indicator, extended DMP."""
