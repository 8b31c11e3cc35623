"""The training app (:mod:`training.train`) and its parts. Importing the package registers the config schemas of
every component with Hydra's ConfigStore (:mod:`training.configs`), which ``conf/`` extends."""
from .configs import register_configs

register_configs()
