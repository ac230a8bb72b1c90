"""The language-guided active-sensing pipeline (paper Alg. 2), its baselines and evaluation (§V).

config: SensingConfig; methods: the method registry; scorers: viewpoint scores for GMM-MPC;
removal: VB / RB / NB object choice; episode: the jitted episode; runner: its compiled
programs and ``run_episode``;
result: ``EpisodeResult`` and the images of an episode;
robot_time: modelled robot time; evaluate (+ report): Table I and the region-density figure.
"""

from lgas_jax._src.pipeline.config import SensingConfig
from lgas_jax._src.pipeline.episode import EpisodeRecord, sensing_episode
from lgas_jax._src.pipeline.methods import METHODS, PAPER_TABLE, Method, get_method
from lgas_jax._src.pipeline.removal import POLICIES
from lgas_jax._src.pipeline.result import EpisodeResult
from lgas_jax._src.pipeline.robot_time import ROBOT, RobotTimeModel, robot_seconds
from lgas_jax._src.pipeline.runner import run_episode
from lgas_jax._src.pipeline.scorers import Scorer, ig_gain, oracle_coverage

__all__ = ["EpisodeRecord", "EpisodeResult", "METHODS", "Method", "PAPER_TABLE", "POLICIES",
           "ROBOT", "RobotTimeModel", "Scorer", "SensingConfig", "get_method", "ig_gain",
           "oracle_coverage", "robot_seconds", "run_episode", "sensing_episode"]
# evaluate (Table I) lives in lgas_jax._src.pipeline.evaluate; it is not imported here so that
# ``python -m lgas_jax._src.pipeline.evaluate`` runs it cleanly as a script.
