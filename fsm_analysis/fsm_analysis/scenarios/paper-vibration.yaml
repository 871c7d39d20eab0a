# The paper's vibration experiment (section 5, Table 3), rebuilt by the replication protocol
# of docs/replication.md. Two values are calibrated, each from a PID figure of the paper
# (marked CALIBRATED); every other value is set by the rule written beside it.
# Parameter names are those of the nodes (controller / plant / vibration).
name: paper-vibration
description: >
  Voice-coil FSM of equation (1) at 5 kHz with two samples of latency, velocity feedback to
  a damping ratio of 0.7, random vibration of 5 g RMS at the table through a 22 Hz mount
  (about 1.8 g at the mirror), input-equivalent coupling; PID, PID+DOB and PID+ARC.
condition: vibration
duration_s: 10.0           # the paper's plots span seconds; 10 s gives ~200 cycles at 20 Hz
settle_s: 1.0              # discard the start-up transient (longest loop time constant ~0.1 s)
seeds: [0, 1, 2]

controller:
  rate_hz: 5000.0          # 5 kHz control rate (architecture's plausible set-up)
  command_limit: 10.0      # +-10 V amplifier input
  model.num: [455000.0]    # paper eq. (1), V -> mrad
  model.den: [1.0, 32.5, 77000.0]
  model.unit_rad: 0.001
  velocity.source: difference
  velocity.cutoff_hz: 1000.0   # rule: first-order filter at fs/5 (12 deg of lag at 200 Hz)
  feedback.alpha: 0.7823829316798352   # rule: damping ratio 0.7 (paper section 2.2, eq. 2)
  pid.p: 104.7             # rule: MIGO, max integral gain s.t. Ms <= 1.4 (fsm_control.tuning)
  pid.i: 118600.0
  pid.d: 0.3497
  pid.d_cutoff_hz: 1000.0  # rule: same filter as the velocity estimate
  pid.d_source: error
  pid.antiwindup: back_calculation
  pid.i_clamp: 10.0        # rule: the command limit
  dob.q_cutoff_hz: 146.8   # rule: raise until the whole loop reaches Ms = 2 (first crossing)
  dob.q_order: 2           # rule: the relative degree of the plant (minimum order)
  dob.q_type: binomial
  dob.latency_samples: 2   # rule: the plant's known total latency
  arc.k: 0.7445            # rule: raise until the whole loop reaches Ms = 2 (first crossing)
  arc.gamma: 63.06         # rule: K^2/(4 Jn), critically damped error dynamics
  arc.d_min: -10.0         # rule: +-command limit
  arc.d_max: 10.0
  arc.model: compensated

plant:
  model.num: [455000.0]    # true plant = the nominal model (the paper's corrected model)
  model.den: [1.0, 32.5, 77000.0]
  model.unit_rad: 0.001
  model.delay_s: 0.0
  sensor.noise_rms: 1.6196e-06   # CALIBRATED: PID static RMS = 1.6938 urad (Table 2)
  sensor.noise_color_hz: 0.0     # white
  sensor.quantization: 0.0
  sensor.bandwidth_hz: 0.0
  sensor.latency_samples: 1      # rule: one sample of measurement latency
  command_latency_samples: 1     # rule: one sample of computation latency (2 in total)
  command_limit: 10.0
  substeps: 4
  coupling: [0.0023544, 0.0023544]  # CALIBRATED: PID vibration RMS = 82.4228 urad (Table 3), V/(m/s^2)

vibration:
  profile: paper-table     # 5 g RMS table profile (fsm_vibration.profiles), rule in its description
  rms_g: 5.0               # paper section 5.1: "average value is 5G"
  mount.enabled: true
  mount.f_n_hz: 22.0       # rule: mount resonance near the PID error peak (paper: 20 Hz)
  mount.zeta: 0.05         # with the profile gives ~1.79 g at the mirror (paper: 1.8 G)
  seed: 0

rules:
  sensor.noise_rms: calibrated so that PID static RMS = 1.6938 urad (exact H2 norm of the loop)
  coupling: calibrated so that PID vibration RMS = 82.4228 urad (frequency-domain prediction)
  pid: MIGO (Astrom & Hagglund 2006), maximise i subject to Ms <= 1.4 of the discrete loop
  dob.q_cutoff_hz: largest Q cutoff with Ms <= 2 for every smaller cutoff
  arc.k: largest K with Ms <= 2 for every smaller K, Gamma = K^2/(4 Jn)
  feedback.alpha: damping ratio 0.7 of the compensated plant (paper eq. 2)

calibration:
  sensor.noise_rms: {target_urad: 1.6938, figure: 'Table 2, PID RMS', mode: pid}
  coupling: {target_urad: 82.4228, figure: 'Table 3, PID RMS', mode: pid}
