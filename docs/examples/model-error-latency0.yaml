# model-error with the structural mode (810-990 Hz, zeta 0.01-0.04) at the nominal latency
name: model-error-latency0
command_latency_samples: 0
