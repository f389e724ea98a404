"""Stage II: frozen V-JEPA2 encoder J, action-conditioned latent predictor W, subgoal reward.

atomvla train world-model --config tiny (--dataset DATASET | --synthetic) --steps N --out WM
atomvla train grpo --init CKPT --world-model WM (--dataset DATASET | --synthetic) --steps N --out CKPT2

wm = LatentWorldModel.load("WM")                        # model.py (safetensors + JSON, no pickle)
z = LatentCache(wm.encoder, "cache/").get(episode)      # encoder.py: (T, tokens, D) per episode
tg = state_targets(episode, z, t, wm.horizon)           # reward.py: z_t, J(O_b(t)), J(O_{T-1}), a*
terms = SubgoalReward(wm).score([tg], chunks[None])     # (1, K) E_sub, E_goal, D, r for K chunks
"""

from .config import WORLD_MODEL_CONFIGS, EncoderConfig, PredictorConfig, WorldModelConfig, get_world_model_config  # noqa: F401
from .encoder import LatentCache, LatentEncoder  # noqa: F401
from .model import JointNormalization, LatentWorldModel  # noqa: F401
from .predictor import ActionConditionedPredictor  # noqa: F401
from .reward import RewardTerms, RewardWeights, StateTargets, SubgoalReward, reward_terms, state_targets, subgoal_frame  # noqa: F401
