# ectlab default configuration -- sized so that `snakemake -j2 all` runs the whole study
# (13 policies, six cells, every table and figure, the layout study) on 2 CPU cores: the
# Spatial (two tasks) and Goal (five tasks) suites, the paper's two core suites, 20 trained
# demos per task.  The current `all` has not been timed.  The last measured wall time, 115
# minutes at 997037d on a shared 2-core machine, is of an older pipeline: before the layout
# study joined `all` (60 CPU-minutes more, measured on its own) and before the current
# training recipe (docs/results.md).  config/paper.yaml holds the paper's scale (four suites
# x ten tasks, 50 demos).  What each key means: config/README.md.
# Schema (types, ranges, defaults): ectlab/schemas/config.schema.json
# Check a file with:  python -m ectlab.config check config/config.yaml

seed: 0                  # master seed; every random draw in the pipeline derives from it
suites:                  # task suites to run (any of: spatial, object, goal, long)
  - spatial
  - goal
tasks_per_suite:         # the first N tasks of each suite (1..10; one count for all suites, or per suite)
  spatial: 2
  goal: 5                # five Goal tasks, so that the Task cell's new instructions recombine
                         # trained objects (bowl, mug, cube, can) and destinations (plate, basket)
external_policies: []    # your own policies on every stored episode, e.g.
                         # - {name: oracle, factory: "ectlab.eval.external:oracle_policy"}
                         # - {name: pi0, remote: "ws://127.0.0.1:8000"}   # a policy server (openpi's protocol)
                         # (rule evaluate_external; results/tables/external_policies.{csv,md})

sim:
  image_size: 64         # square camera resolution in pixels (16..256)
  control_hz: 20         # control frequency in Hz; 1/control_hz must be a multiple of physics_dt
  physics_dt: 0.002      # MuJoCo physics time step in seconds (write decimals, not 2e-3)

demos:
  n_per_task: 24         # successful expert demonstrations kept per task (>=1): 20 trained on + 4 held out
  max_attempts_factor: 3 # attempts cap per task = max_attempts_factor * n_per_task
  layout_noise: 0.02     # m, half-width of the uniform object placement noise (0..0.1)
  waypoint_noise: 0.005  # m, noise added to the scripted expert's waypoints (0..0.05)
  action_noise: 0.0      # DART: std (action units) of noise on the executed translation; the label stays the expert's (0 = off)

resources:
  demo_threads: 1        # threads per demo-generation job
  counterpart_threads: 1 # threads per counterpart-construction job

counterparts:            # ECT data: mirrored / shifted counterparts, replayed and filtered
  center: [0.0, 0.0]     # workspace centre (x, y) in m that mirrors reflect through
  max_sources_per_task: null   # transform at most this many demos per task (null: all)
  replay_step_factor: 1.5      # abandon a replay after ceil(1.5 * source length) + margin steps (null: 900)
  replay_step_margin: 50
  transforms:            # per-suite families (paper Table ect_transform_provenance)
    spatial:             # mirrors
      - {name: mirror_x, mirror: x, shift: [0.0, 0.0]}            # front-back
      - {name: mirror_y, mirror: y, shift: [0.0, 0.0]}            # left-right
      - {name: mirror_xy, mirror: xy, shift: [0.0, 0.0]}          # both: a 180-degree rotation
    object:              # y-mirror, x-mirror + x-shift, xy-mirror + xy-shift (not the bare x-mirror)
      - {name: mirror_y, mirror: y, shift: [0.0, 0.0]}
      - {name: mirror_x_shift, mirror: x, shift: [0.08, 0.0]}
      - {name: mirror_xy_shift, mirror: xy, shift: [0.06, 0.06]}
    goal:                # the y-mirror only: the x- and xy-mirrors put the cabinet off the table, over the
                         # arm's home pose (invalid initial scenes, 0% yield); no shift within +-0.16 m
                         # makes them valid, so they are dropped: the paper keeps a construction that is
                         # action-valid and visually separable; the yield >= 50% bar is ectlab's, not the paper's
      - {name: mirror_y, mirror: y, shift: [0.0, 0.0]}
    long:                # a shift-augmented mix
      - {name: mirror_y, mirror: y, shift: [0.0, 0.0]}
      - {name: shift_left, mirror: null, shift: [0.0, 0.06]}
      - {name: mirror_y_shift_front, mirror: y, shift: [0.06, 0.0]}
  object_centric:        # ECT data that break the layout cue (ectlab.data.object_centric; methods ect_obj_data /
                         # ect_obj_loss): the fixtures stay, the named object is drawn elsewhere (>= min_shift from
                         # its source, >= keep_away from every other item's nominal slot, i.e. never where a Swap
                         # puts it), the pick segment is translated with it, replayed and kept if the goal holds.
                         # object_shuffle also redraws the other objects, so the named one must be told by its look.
                         # Single-stage pick-and-place tasks only (a drawer or a push task gets none).
    spatial:
      - {name: object_shift, copies: 1, min_shift: 0.08, keep_away: 0.06, others: fixed}
      - {name: object_shuffle, copies: 2, min_shift: 0.08, keep_away: 0.06, others: shuffle}
    goal:
      - {name: object_shift, copies: 1, min_shift: 0.08, keep_away: 0.06, others: fixed}
      - {name: object_shuffle, copies: 2, min_shift: 0.08, keep_away: 0.06, others: shuffle}
  object_replay_step_factor: null   # object-centric replays get the full 900-step budget (a moved object's
                                    # path is longer than its source's)

training:                # the flow-matching policies (paper Sec. 5.1, App. A, G.1, G.3)
  demos_per_task: 20     # originals per task in the 100% pool (seeded nested subset; null: all)
  heldout_per_task: 4    # demos per task set aside first as the validation split, never trained on
  grid:                  # one job per (arch, method, scale, seed); matched steps and batch size
    - {arch: prefix, method: standard, scale: 100, seeds: [0, 1, 42]}
    - {arch: prefix, method: ect_data, scale: 100, seeds: [0, 1, 42]}
    - {arch: prefix, method: ect_loss, scale: 100, seeds: [0, 1, 42]}   # ECT data + ECT loss
    - {arch: prefix, method: ect_obj_loss, scale: 100, seeds: [0, 1, 42]}   # the same on the object-centric
                         # counterparts (counterparts.object_centric) instead of the mirrors (issue 38)
    - {arch: prefix, method: standard, scale: 50, seeds: [0]}           # data-scale sweep
    - {arch: prefix, method: standard, scale: 25, seeds: [0]}
    - {arch: cross, method: standard, scale: 100, seeds: [0]}           # GR00T-like family
    - {arch: cross, method: ect_data, scale: 100, seeds: [0]}
                         # method original_ect_loss ("original data + ECT loss", paper Sec. 5.3) is
                         # not in this grid: the LIBERO-analog tasks hold no natural pairs (one
                         # instruction, one noisy layout each); add an entry for multi-layout data
  natural_pairs:         # its pair index (ectlab.training.natural_pairs), built only when a grid entry uses it
    min_displacement: 0.06   # m: "different layout" = a goal object/fixture starts more than this apart
    partners_per_demo: 1     # seeded partners per demo (same instruction, different layout)
  steps: 5000            # optimiser updates per model
  batch_size: 32         # examples per update (ect_loss: 16 matched pairs)
  lr: 0.001              # peak learning rate (AdamW, linear warm-up, cosine decay)
  warmup_steps: 300      # warm-up updates
  ema_decay: 0.99        # EMA of the weights, used for evaluation (0 disables)
  validate_every: 1000   # validate the EMA weights on the held-out split every N updates (and at the end)
  recipe:                # the training recipe every grid job shares (and the layout study's and mech's models),
                         # chosen by the recipe studies on ID success and offline probes only:
                         # docs/recipe_study.md, then docs/first_step_study.md (the default tasks)
    policy:              # PolicyConfig overrides (also: vision_coords, vision_keypoints, time_beta_alpha, ...)
      proprio_features: [gripper_qpos]   # proprio = gripper opening only: absolute EEF pose and joints
                                         # let ECT policies tell mirrored branches apart without the image
      aux_head: grasp_place              # auxiliary head on the action expert's conditioning: the demo's grasp
                                         # and release TCP positions (training labels only, never an input)
    train:               # TrainConfig overrides (also: color_jitter, flow_draws, agent_dropout, pair_sampling, ...)
      wrist_dropout: 0.5 # blank the wrist image of half the training examples, so the agent view must
                         # carry the branch choice (ECT data ID 26/40 vs 15/40 without; Standard 32/40)
      aux_weight: 0.25   # weight of the auxiliary loss
      early_steps: 16    # first-step focus: the first chunk (t < 16) of every demo drawn 5x as often;
      early_weight: 5.0  # with the auxiliary head: ECT data ID 51/70 vs 9/70, t = 0 branch accuracy 0.94 vs 0.71
  horizon: 16            # action-chunk length H
  checkpoint_every: 1000 # resume point interval
  device: auto           # auto = CUDA when available
  threads: 1             # torch threads per job (= Snakemake threads; 2 jobs x 1 thread beat 1 x 2 on 2 cores)
  mem_mb: 4000           # memory per job
  runtime: 120           # minutes per job (cluster)
  gpus: 0                # GPUs per job (cluster)

eval:                    # perturbation-cell evaluation (LIBERO-PRO protocol, paper App. B)
  cells: [id, sem, obj, swap, task, env]   # sem/obj/env nuisance; swap/task counterfactual
  episodes_per_task: 10  # stored episodes per task and cell (paper: 50)
  oracle_min_rate: 0.9   # oracle_check fails, naming suite and cell, below this oracle success (a broken cell)
  probe_episodes_per_rule: 5  # targeted probes (paper App. C rules) per task and rule, first seed of each method; 0 = off
  n_envs: 8              # envs stepped in lockstep, one batched policy call per replan
  n_exec: 8              # actions of a chunk executed open-loop before replanning
  settle_steps: 10       # zero actions (gripper open) before the policy acts
  terminate_on_success: true  # end an episode when its goals hold (LIBERO's done); success = predicate at termination
  horizon: null          # policy steps per episode; null = per-suite defaults (ectlab.eval.rollout)
  torch_threads: 1       # inference threads (1 is fastest for this small policy on 2 cores)
  threads: 1             # Snakemake threads per evaluation job
  mem_mb: 3000           # memory per evaluation job
  posgen:                # position-generalization curve (issue 38 item 3; ectlab.eval.posgen): a DEVELOPMENT
                         # cell family (levers are chosen on it, never on swap/task); target `posgen`
    distances_cm: [0, 2, 4, 8, 12, 16]  # displacement of the moved item from the id cell's base scene (0 = id)
    episodes_per_task: 5 # episodes per task, family and distance (paired: episode i shares its base scene)
    targets: [object, place]  # object: the named object moved, fixtures held; place: the destination fixture moved
    models: main_prefix  # main_prefix: the prefix models at stats.main_scale (12 here); main: + cross; all: the grid
    in_all: true         # part of `all` (false: only `snakemake posgen`). Measured at 19391f1 on the shared 2-core
                         # machine with 2 episodes: 144 episodes per model (12 task-families x 6 distances x 2;
                         # goal_00 has no object to move, Goal's push none of these 5 tasks) cost 70 CPU-s for an
                         # untrained default-recipe prefix policy (every episode runs its full horizon: an upper
                         # bound). With 5 episodes (360 per model) ~3 CPU-minutes per model, ~35 for the 12
                         # models: about 11% of the ~305 CPU-minutes of `all`

stats:                   # statistics of the paper tables and figures (paper App. I)
  bootstrap: 1000        # hierarchical-bootstrap replicates B (seeds, then rollouts)
  seed: 0                # bootstrap seed; each interval derives its own generator from it
  alpha: 0.05            # intervals have coverage 1 - alpha (Wilson, Newcombe, bootstrap)
  main_scale: 100        # data scale (% of demos) of the main tables

mech:                    # mechanistic diagnostics (paper Sec. 4, App. D); target `mech`, NOT part of `all`
                         # (a diagnostic with models of its own, 36 CPU-minutes measured at 29e5ad9; docs/mech.md)
  suite: goal            # suite of the diagnosis models (must be one of `suites`)
  tasks: 10              # the diagnosis models train on the first N tasks of the suite: N readout candidates
  archs: [prefix, cross] # one Standard diagnosis model per family (100% data, the training recipe above)
  train_seed: 0          # training seed of the diagnosis models
  cells: [sem, task]     # cells they are rolled out on: their other-task retrievals under the cell's new wording
                         # become readout queries (id, swap, obj, env deliver the source wording)
  episodes_per_task: 10  # stored episodes per task and cell of the diagnosis suite
  min_queries: 20        # fewer other-task retrievals than this: the Task-cell failures are added (tables say so)
  injection_rollouts: 4  # rollouts per (source, target) pair and condition of the persistent injection

layout_study:            # the fixed-budget layout study (paper Sec. 5.3, App. H.1: the UR5e analog) and the
                         # CALVIN analog on its multi-layout data (ectlab.layout_study); target `layout_study`
                         # (60 CPU-minutes measured at 29e5ad9 at these sizes, one seed: docs/layout_study.md)
  in_all: true           # build it as part of `all` (false: only `snakemake layout_study` builds it)
  budget: 64             # B: demonstrations per main model (multiple of 16: 4 objects x 4 layouts). Standard:
                         # B/4 per object in the original layout; ECT: B/16 per object in each of the 4 layouts
  seeds: [0]             # training seeds of every model (one job per model and seed; the paper: one model per row)
  companions: true       # train the Swap companions (each ECT model without the layout that coincides with the
                         # swapped configuration, the y-mirror); false: the ECT rows' Swap entries stay empty
  calvin: true           # train the CALVIN analog's two constructed-counterpart models (its other two rows reuse
                         # the ECT data and ECT data + ECT loss models, whose data and method are the same)
  transforms:            # CALVIN analog: transforms of the constructed counterparts (mirrors through
                         # counterparts.center), applied to every demo of every layout, replayed and filtered
    - {name: mirror_x, mirror: x, shift: [0.0, 0.0]}
    - {name: mirror_y, mirror: y, shift: [0.0, 0.0]}
    - {name: mirror_xy, mirror: xy, shift: [0.0, 0.0]}
  waypoint_noise: 0.005  # m, noise on the scripted expert's waypoints (as demos.waypoint_noise)
  max_attempts_factor: 3 # attempts cap per (task, layout) file = factor x demos needed
  steps: 5000            # optimiser updates of every model (compute-matched; lr, warm-up, EMA, recipe: training.*)
  batch_size: 32         # examples per update (paired modes: 16 pairs)
  episodes:              # stored evaluation episodes per cell (App. H.1 counts in brackets)
    id: 5                # per object, original layout (10)
    sem: 3               # per object, paraphrased instruction (5)
    attribute: 3         # per variant: the white jar / the white basket (5)
    unseen_pos: 5        # per object, every entity in no training layout (10)
    unseen_obj_pos: 5    # the white jar at unseen positions (10)
    swap: 5              # per target (can, jar), the two exchanged in the original layout (10)
  unseen_min_distance: 0.08  # m: an unseen placement lies farther than this from its own position in every layout
  horizon: 300           # policy steps per episode (the expert's demos take about 120-145 steps)
  oracle_min_rate: 0.9   # the study's oracle check fails, naming the cell, below this oracle success

rl:                      # RL post-training with PPO (paper App. G.4, pi-RL; ectlab.rl); target `rl`, NOT part of
                         # `all`. One arm at this size: 4.7-5.7 CPU-minutes of PPO, 5.3-6.3 of its paired start
                         # curve and 3.9-4.4 of evaluation on every cell (two suites), measured at 9d7c07d on the
                         # default run's seed-0 models, two jobs on two cores (docs/rl.md)
  arms:                  # imitation models post-trained: one job per (arch, method, seed) at data scale `scale`
    - {arch: prefix, method: standard, seeds: [0]}
    - {arch: prefix, method: ect_data, seeds: [0]}
    - {arch: prefix, method: ect_loss, seeds: [0]}   # ECT data + ECT loss
  scale: 100             # data scale of the models post-trained (each arm must be in training.grid)
  n_envs: 8              # simulators in lockstep during a rollout
  rollout_epochs: 5      # episodes per simulator and update: 40 fresh id-cell episodes per update
  rollout_steps: 240     # policy steps per RL episode (ends earlier on success), as the paper
  n_exec: null           # actions executed per chunk = one PPO transition (null: eval.n_exec)
  updates: 20            # PPO updates; the curve has one training-time success point per update
  flow_steps: 3          # stochastic Euler steps of the Flow-Noise chain (its log-prob is tractable)
  noise_scale: 0.1       # sigma of the injected noise per flow step (normalised action units)
  learn_noise: false     # true: sigma learnable per step and action dim, clamped to [noise_min, noise_max]
  noise_min: 0.01
  noise_max: 0.5
  lr: 0.000005           # Adam learning rate of the policy   } RLinf's stock PPO settings for pi0.5 (the paper's
  value_lr: 0.0001       # Adam learning rate of the value head } recipe; libero_spatial_ppo_openpi_pi05.yaml);
                         # 3e-5 / 3e-4 / 4 passes moved the policy out of the clip range (mean clip fraction 0.68,
                         # approx. KL 0.4 per update, training-time success 87.5% -> 80%; docs/rl.md)
  noise_lr: 0.0003       # Adam learning rate of log sigma (learn_noise only)
  clip: 0.2              # PPO ratio clip
  gamma: 0.99            # discount per chunk
  gae_lambda: 0.95       # GAE lambda
  value_coef: 0.5        # weight of the value loss
  entropy_coef: 0.0      # entropy bonus (moves a learnable sigma only)
  kl_coef: 0.0           # KL penalty to the imitation start (0 = off)
  ppo_epochs: 1          # passes over each update's rollout (RLinf's stock update_epoch)
  minibatch: 128         # transitions per optimiser step
  grad_clip: 1.0         # global gradient-norm clip
  ratio_level: chunk     # chunk: one ratio per chain (its full log-prob); dim: one per chunk entry
  logp_entries: executed # chunk entries in the log-prob: executed (the n_exec that act, as RLinf) or all H
  lr_schedule: fixed     # fixed (lr) or adaptive (rsl_rl: lr times or over 1.5 per step, approx. KL near desired_kl)
  desired_kl: 0.01
  lr_min: 0.000001
  lr_max: 0.001
  normalize_advantages: true
  value_grad_encoder: false  # the value head reads a detached context (the value loss leaves the encoder alone)
  critic_warmup: 0       # first N updates train the value head only
  final_rollout: true    # one more rollout after the last update: the final training-time success
  eval_num_steps: null   # Euler steps of the RL model's evaluation (null: the imitation model's own)
  seed: 0                # RL seed (episodes, chain noise, minibatch order), shared by every arm
  checkpoint_every: 1    # resume point interval (updates)
  device: cpu            # where the policy runs (auto = CUDA when available; the simulators use the CPU)
  threads: 1             # torch threads per RL job
  mem_mb: 4000
  runtime: 60            # minutes per RL job (cluster)
