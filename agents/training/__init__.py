"""Training the CSA gate with torchrl: one algorithm a module, each a loss and an update.

- ``modules``: what every algorithm shares (the gate over the env layout, the soft gate,
  choice -> env action, the critic);
- ``options`` (``--credit options``, default): every option of every slot judged per frame,
  the logits regress the option values;
- ``peer_ppo`` (``--credit peer``): PPO with one decision, ratio and advantage per peer slot;
- ``agent_ppo`` (``--credit agent``): torchrl's ClipPPOLoss and GAE on one reward per agent;
- ``learner``: the Learner and ``build_learner(env, args)``; ``scripts/train.py`` is its command line.
"""

from agents.training.modules import OBS, ChoiceToEnvAction, Critic, GateLogits, PeerChoices, choosable, obs_keys
from agents.training.options import OptionValueLoss, option_values
from agents.training.peer_ppo import PeerPPOLoss, peer_rewards

__all__ = [
    "OBS",
    "ChoiceToEnvAction",
    "Critic",
    "GateLogits",
    "OptionValueLoss",
    "PeerChoices",
    "PeerPPOLoss",
    "choosable",
    "obs_keys",
    "option_values",
    "peer_rewards",
]
