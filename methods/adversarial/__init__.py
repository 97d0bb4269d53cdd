"""Building blocks shared by the adversarial methods (MDFL's feature separation and BiGAN).

* :func:`conv_trunk` — DCGAN-style strided-conv stack 64×64 → 4×4 (encoders and discriminators);
* :class:`Decoder64` — DCGAN generator/decoder, latent vector → 64×64 image in [-1, 1];
* :func:`d_loss` / :func:`g_loss` — the standard and non-saturating GAN losses on logits;
* :func:`discriminator_accuracy` — fraction of real and fake samples the discriminator gets right.
"""
from .blocks import Decoder64, conv_trunk, init_dcgan_weights
from .losses import d_loss, discriminator_accuracy, g_loss

__all__ = ["Decoder64", "conv_trunk", "init_dcgan_weights", "d_loss", "g_loss", "discriminator_accuracy"]
