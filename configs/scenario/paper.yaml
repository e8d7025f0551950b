# The paper's §V-A setting, every value it states written out (values the paper leaves open
# keep their documented defaults in marl_uav/config.py: area placement, payload D, λ, seed).
gds:
  count: 4
flight:
  altitude_m: 100.0
  speed_mps: 30.0
  mission_s: 60.0
  num_slots: 48
  start: [0.0, 0.0]
  end: [0.0, 0.0]
path:
  kind: circle
  center: [0.0, 300.0]
  radius_m: 150.0
channel:
  bandwidth_hz: 1000000.0
  tx_power_dbm: 10.0
  ref_gain_db: -50.0
  noise_dbm: -110.0
timing:
  n_sync: 4
  n_local: 1
offload:
  max_offload: 2
  ratios: [0.0, 0.2, 0.4, 0.55]
reward:
  d_max_m: 800.0
