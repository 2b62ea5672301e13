# Ablation (test time): the hardware twin without its encoder zero offsets.
plant:
  ros__parameters:
    twin: {encoder_offset_counts: [0, 0]}
