"""UIVNav: underwater information-driven vision-based navigation via imitation learning."""

from gymnasium.envs.registration import register

__version__ = "0.1.0"

register(id="uivnav/Survey-v0", entry_point="uivnav.sim.env:SurveyEnv")
