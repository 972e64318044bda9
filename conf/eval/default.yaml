# Closed-loop evaluation (src/sdagger_cli/learning/evaluate.py).
samples: 10000        # steps the learned policy drives alone (the paper's 10000 samples)
cars: 4               # cars driving side by side (one batched inference per step), samples/cars steps each
