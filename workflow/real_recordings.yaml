# Overlay for the real kinesthetic recordings in ../shared/demos/franka-pouring:
#   snakemake --cores 2 --configfile workflow/real_recordings.yaml
# Only these keys change; everything else comes from config.yaml.
demos:
  dir: ../shared/demos/franka-pouring
  format: libfranka            # raw O_T_EE logs: 16 numbers a line, column-major 4x4, no timestamps
  sample_rate: 1000.0          # Hz (libfranka's control rate)
stiffness:                     # the paper's bounds for pouring water
  translation: {kmin: 200.0, kmax: 550.0}
  rotation: {kmin: 10.0, kmax: 20.0}
paths:
  interim: data/interim/real
  reports: reports/real
  logs: data/interim/real/logs
