"""Reports the server serves as artifacts: policy diversity, t-SNE, consistency plots."""
