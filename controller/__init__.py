"""softhand: controller."""
