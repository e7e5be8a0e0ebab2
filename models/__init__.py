"""PyTorch models: VA-MVSNet (released and paper gates) and the MVSNet baseline."""
from pvamvs.models.config import ARCHS, ModelConfig
from pvamvs.models.network import DepthNet, build_model

__all__ = ["ARCHS", "ModelConfig", "DepthNet", "build_model"]
