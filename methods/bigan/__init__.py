"""BiGAN (Donahue, Krähenbühl & Darrell, *Adversarial Feature Learning*, ICLR 2017) as the ``bigan`` method."""
from .config import PROFILES, BiGANConfig
from .method import BiGAN

__all__ = ["BiGAN", "BiGANConfig", "PROFILES"]
