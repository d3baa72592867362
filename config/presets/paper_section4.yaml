# The source paper's section-4 case: a 1 kg payload with 1.0e-3 kg m^2 inertia on the
# default 1 m link; everything else as config/default.yaml.
#   sff_twin frequencies --config config/presets/paper_section4.yaml --boundary locked-hub --hub-speed 5
sff_twin:
  ros__parameters:
    link:
      length: 1.0
    payload:
      mass: 1.0
      inertia: 1.0e-3
