# model-error without the extra structural mode: gain +/-20 %, damping +/-30 %,
# stiffness +/-10 %, command latency +/-1 sample (the mode at 990 Hz, zeta 0.01 with one
# more sample of latency destabilises the shared differential-feedback loop for any gain)
name: model-error-no-mode
mode_hz: null
