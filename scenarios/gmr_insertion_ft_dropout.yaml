# python -m scenarios.gmr_insertion --config scenarios/gmr_insertion_ft_dropout.yaml: the insertion (on top of
# scenarios/gmr_insertion.yaml) with an F/T sensor that drops 1 % of its samples in bursts of 1-20 ms (NaN on
# ft.wrench_sensor / ft.wrench_tcp, ft.healthy 0) and the Cartesian controller bridging up to 50 ms of them with the
# last finite reading; the GMR admittance holds its command meanwhile (docs/notes/station.md, "F/T faults").  The
# demonstrations are recorded with the dropouts too (their lost samples left out), under their own cache key.
station:
  ft:
    dropout_rate: 0.01
  cartesian:
    wrench_hold_time: 0.05
