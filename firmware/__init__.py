"""What runs on one cell's MC68HC11: sans-io logic plus a thin trio task per cell."""
