"""Commands beyond the loop: driving and video, pictures, benchmarks and the demo."""
