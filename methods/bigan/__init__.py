"""BiGAN (Donahue, Krähenbühl & Darrell, *Adversarial Feature Learning*, ICLR 2017) as the ``bigan`` method."""

#: What `vprbench list` shows of the method(s) this module registers, read from the source without
#: importing it (vprbench.plugins.method_registry): summary = the class docstring's first line.
VPRBENCH_METHODS = {
    'bigan': {"summary": 'BiGAN (Donahue et al., ICLR 2017) encoder descriptors; see the module docstring.', "learned": True, "weights": None},
}
from .config import PROFILES, BiGANConfig
from .method import BiGAN

__all__ = ["BiGAN", "BiGANConfig", "PROFILES"]
