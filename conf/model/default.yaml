# The paper's multi-task network (section Network Architecture), sized for ~2000 samples/s on 2 CPU cores.
conv_channels: [12, 24, 32, 32]
conv_kernels: [[7, 11], [5, 5], [3, 3], [3, 3]]   # large kernels on Conv1 and Conv2
conv_strides: [[2, 4], [2, 2], [2, 2], [1, 1]]
visual_fc: [64, 32]     # visual encoder FCs; the last feeds the steering output
lstm_hidden: 16         # LSTM over the past speed profile
speed_fc: [16]          # FCs after the LSTM
head_fc: 32             # hidden width of the speed and class heads on [visual, speed] features
wheel_angle_input: false  # named variant: the previous executed steering command beside the speed profile
