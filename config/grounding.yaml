# The grounding study of issue 38 on the default tasks: Standard, the paper's ECT (mirrors,
# ECT data + ECT loss) and ECT on the object-centric counterparts (counterparts.object_centric),
# three seeds each, plus ECT-obj data (independent sampling) on seed 0; every cell, the probes,
# the position-generalization curve and the paper tables.  Everything else (recipe, updates,
# batch, cells, episodes) is config/config.yaml's, so its models, records and tables are the
# default run's own (the same params give the same outputs).
#   snakemake -j2 tables_all figures_all posgen --configfile config/grounding.yaml
training:
  grid:
    - {arch: prefix, method: standard, scale: 100, seeds: [0, 1, 42]}
    - {arch: prefix, method: ect_loss, scale: 100, seeds: [0, 1, 42]}
    - {arch: prefix, method: ect_obj_loss, scale: 100, seeds: [0, 1, 42]}
    - {arch: prefix, method: ect_obj_data, scale: 100, seeds: [0]}
layout_study:
  in_all: false
