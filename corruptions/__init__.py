"""The 15 ImageNet-C corruptions (bethgelab imagecorruptions 1.1.2) on uint8 RGB images."""

#: imagecorruptions' canonical order
NAMES = (
    "gaussian_noise", "shot_noise", "impulse_noise",
    "defocus_blur", "glass_blur", "motion_blur", "zoom_blur",
    "snow", "frost", "fog", "brightness",
    "contrast", "elastic_transform", "pixelate", "jpeg_compression",
)
