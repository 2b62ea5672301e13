# Ablation (test time): the hardware twin without its one sample of I/O latency.
plant:
  ros__parameters:
    twin: {latency_samples: 0}
