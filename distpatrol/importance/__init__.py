"""The importance models end to end: datasets of partial observations, VAE-UNet training and tuning, and the model comparison."""
