"""Celery workers: PPO, rollouts, rendering, reward-model training and fine-tuning."""
