"""Task modules: `base` (the contract), `shadow_hand`, `hand_over`, `catch` (the catch family)."""
