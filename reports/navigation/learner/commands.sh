#!/usr/bin/env bash
# The learner probes of reports/navigation/learner.md (GEE navigation, the shipped policy's recipe:
# curriculum, geodesic shaping towards the greedy matching, 16 envs x 64 steps). Each run writes
# runs/l11/<name>/ (each command's stdout went to runs/l11/<name>.log; progress.csv, validation.csv: 50 cross-corridor episodes, seeds 5000 + k).
set -euo pipefail
export OPENBLAS_NUM_THREADS=1
BASE="multientity train navigation --reward-form paper --encoder gee --terrain curriculum --shaping-metric geodesic --shaping-target matching --validate-every 200"
# all four changes together (stopped by hand at iteration ~355 when both seeds had stalled):
for s in 0 1; do
  $BASE --reward-form potential --normalize-observations --scale-rewards --no-bootstrap-time-outs \
        --iterations 2000 --minutes 95 --seed $s --out runs/l11/gee_fixed_s$s
done
# one change at a time against today's recipe (the table's reward, bootstrapped time-outs), 400 iterations:
$BASE --iterations 400 --reward-form paper --seed 1 --out runs/l11/paper_s1
$BASE --iterations 400 --reward-form paper --seed 2 --out runs/l11/paper_s2
$BASE --iterations 400 --reward-form potential --no-bootstrap-time-outs --seed 1 --out runs/l11/potential_s1
$BASE --iterations 400 --reward-form potential --bootstrap-time-outs --seed 1 --out runs/l11/potboot_s1
$BASE --iterations 400 --reward-form paper --no-bootstrap-time-outs --seed 1 --out runs/l11/paperterm_s1
$BASE --iterations 400 --reward-form paper --bootstrap-time-outs --normalize-observations --scale-rewards \
      --seed 1 --out runs/l11/normscale_s1
# each run's logs are copied into the report folder, then the table (recipes.md and .png):
for r in gee_fixed_s0 gee_fixed_s1 paper_s1 paper_s2 potential_s1 potboot_s1 paperterm_s1 normscale_s1; do
  d=reports/navigation/learner/$r; mkdir -p $d
  cp runs/l11/$r/{progress.csv,validation.csv,run.json} $d/; cp runs/l11/$r.log $d/train.log
  [ -f runs/l11/$r/learning_curves.png ] && cp runs/l11/$r/learning_curves.png $d/
done
multientity compare-runs \
  "table's reward, bootstrapped time-outs (today)=reports/navigation/learner/paper_s1,reports/navigation/learner/paper_s2" \
  "potential reward, terminal time-outs=reports/navigation/learner/potential_s1" \
  "potential reward, bootstrapped time-outs=reports/navigation/learner/potboot_s1" \
  "table's reward, terminal time-outs=reports/navigation/learner/paperterm_s1" \
  "table's reward + obs. normalisation + reward scaling=reports/navigation/learner/normscale_s1" \
  "all four (potential, terminal, normalisation, scaling)=reports/navigation/learner/gee_fixed_s0,reports/navigation/learner/gee_fixed_s1" \
  "before this change: seed 0 (code of 01de6db)=reports/navigation/snapshot_400/gee_validation.csv" \
  --out reports/navigation/learner/recipes.md

# ---- second round: today's recipe to 5 M agent-steps, and the offset reward ----
# paper_s1 / paper_s2 above were continued to 2000 iterations (about 5 M agent-steps) with
#   multientity train navigation --out runs/l11/paper_sN --resume --iterations 2000
# They were resumed at iterations 400 (s1, s2), 1140 (s1) and 660 (s2); for a few minutes around
# iterations 1080-1140 (s1) and 600-660 (s2) a second, duplicate resume ran on the same folder
# and its lines are interleaved in train.log; it was killed and the run resumed from the
# surviving process's checkpoint, so progress.csv holds one consistent history. Validation was
# off between iterations 400 and 1140 (s1) / 660 (s2) because the first resume did not pass
# --validate-every (a resume now keeps the run's validation settings).
# The offset reward (sim/navigation.py reward_form="offset") and other probes, seed 1; each was
# stopped by hand once it was clearly behind the table's reward at the same iteration:
$BASE --iterations 2000 --validate-every 100 --reward-form offset --no-bootstrap-time-outs --seed 1 --out runs/l11/offset_s1  # stopped at ~100
$BASE --iterations 2000 --validate-every 100 --reward-form offset --no-bootstrap-time-outs --seed 2 --out runs/l11/offset_s2  # stopped at ~100
$BASE --iterations 2000 --validate-every 100 --reward-form offset --no-bootstrap-time-outs --scale-rewards --seed 1 --out runs/l11/offscale_s1  # stopped at ~620
$BASE --iterations 2000 --reward-form paper --reward-scale termination=40 --seed 1 --out runs/l11/term40_s1  # stopped at ~230
$BASE --iterations 2000 --reward-form offset --no-bootstrap-time-outs --value-loss-coef 0.002 --seed 1 --out runs/l11/offvc_s1  # stopped at ~150
$BASE --iterations 2000 --reward-form offset --no-bootstrap-time-outs --no-use-clipped-value-loss --seed 1 --out runs/l11/offnoclip_s1  # stopped at ~250
$BASE --iterations 2000 --reward-form offset --no-bootstrap-time-outs --no-use-clipped-value-loss --scale-rewards --seed 1 --out runs/l11/offns_s1  # stopped at ~170
# (logs copied to reports/navigation/learner/<name>/ as above; offset_s1/s2 were moved to runs/l11/dead/ first)
L=reports/navigation/learner
multientity compare-runs "table's reward, bootstrapped time-outs (today), 5 M agent-steps=$L/paper_s1,$L/paper_s2" \
  "offset reward, terminal time-outs, reward scaling=$L/offscale_s1" "offset reward, terminal, no value clipping=$L/offnoclip_s1" \
  "table's reward, termination x4=$L/term40_s1" --out $L/long_runs.md
# concatenation, today's recipe, seed 1 (stopped by hand at iteration 748 of 2000, end of the session;
# resumable from runs/l11/concat_s1/checkpoint.npz at iteration 740):
multientity train navigation --reward-form paper --encoder concat --terrain curriculum --shaping-metric geodesic --shaping-target matching \
  --validate-every 200 --iterations 2000 --seed 1 --out runs/l11/concat_s1

# ---- third round (runs/l13, code of this round): value clipping, terminal time-outs to the collapse,
# ---- loophole-free forms with value clipping, concatenation with sorted entities; seed 1 throughout ----
R3="multientity train navigation --reward-form paper --encoder gee --terrain curriculum --shaping-metric geodesic --shaping-target matching --validate-every 100 --iterations 2000 --no-bootstrap-time-outs --seed 1"
$R3 --no-use-clipped-value-loss --reward-form paper --out runs/l13/papernv_s1                              # stopped at 125
$R3 --no-use-clipped-value-loss --reward-form complete --out runs/l13/complete_s1                         # stopped at 200
$R3 --no-use-clipped-value-loss --reward-form potential --reward-scale distance=50 --out runs/l13/pot50_s1  # stopped at 200
$R3 --reward-form potential --reward-scale distance=15 --out runs/l13/pot15_s1                            # stopped at 367
$R3 --reward-form potential --reward-scale distance=30 --out runs/l13/pot30_s1                            # stopped at 384
$R3 --reward-form complete --scale-rewards --out runs/l13/complsc_s1                                      # stopped at 290
# round 1's paperterm_s1 and potential_s1 (terminal time-outs; ended at iteration 400) continued with this round's code:
cp -r runs/l11/paperterm_s1 runs/l13/paperterm_s1
multientity train navigation --out runs/l13/paperterm_s1 --resume --iterations 2000 --validate-every 100   # stopped at 887
cp -r runs/l11/potential_s1 runs/l13/potential_s1
multientity train navigation --out runs/l13/potential_s1 --resume --iterations 2000 --validate-every 100   # stopped at 1997
# concatenation with each robot's entities nearest first (entity_order="distance"), everything else as concat_s1:
multientity train navigation --reward-form paper --encoder concat --terrain curriculum --shaping-metric geodesic --shaping-target matching \
  --validate-every 200 --iterations 2000 --seed 1 --entity-order distance --out runs/l13/concatsort_s1   # stopped at 692
# (logs copied to reports/navigation/learner/round3/<name>/; potential_s1 stopped at the end of the session)
L3=reports/navigation/learner/round3
multientity compare-runs "table's reward, bootstrapped (round 2)=$L/paper_s1" \
  "table's reward, terminal=$L3/paperterm_s1" "table's reward, terminal, no value clipping=$L3/papernv_s1" \
  "complete, terminal, no value clipping=$L3/complete_s1" "complete, terminal, reward scaling=$L3/complsc_s1" \
  "potential x10, terminal, no value clipping=$L3/pot50_s1" "potential x3, terminal=$L3/pot15_s1" \
  "potential x6, terminal=$L3/pot30_s1" "potential, terminal=$L3/potential_s1" \
  "concat, index order=$L/concat_s1" "concat, nearest first=$L3/concatsort_s1" \
  --training-at 25,50,90,200,400,600 --out $L3/recipes.md
# the mean action against sampled actions on the validation episodes:
python reports/diagnostics/deterministic_vs_sampled.py runs/l13/packpb_s0:300 runs/l13/packpb_s0:400 runs/l11/paper_s2:1400 \
  runs/l11/paper_s2:1600 runs/l13/potential_s1:500 runs/l13/potential_s1:600 runs/l13/paperterm_s1:700 runs/l13/paperterm_s1:800
python reports/diagnostics/deterministic_vs_sampled.py --all runs/l11/paper_s1 runs/l11/paper_s2
# (both outputs in $L3/deterministic_vs_sampled.txt)

# ---- fourth round (runs/l14, code of this round): CleanRL's linear learning-rate annealing instead of the
# ---- KL-adaptive schedule; every snapshot validated with the Beta mean and with sampled actions ----
R4="multientity train navigation --reward-form paper --encoder gee --terrain curriculum --shaping-metric geodesic --shaping-target matching --validate-every 100 --iterations 2000 --schedule linear --learning-rate 3e-4"
$R4 --seed 1 --out runs/l14/lin_s1
$R4 --seed 2 --out runs/l14/lin_s2
$R4 --seed 0 --out runs/l14/lin_s0     # started late, stopped at iteration ~220 (resumable with --resume)
# the same with the loophole-free potential reward and terminal time-outs (stopped by hand at iteration 600):
$R4 --seed 1 --reward-form potential --no-bootstrap-time-outs --out runs/l14/linpot_s1
# centroid with the same schedule:
multientity train centroid --encoder gee --iterations 1000 --seed 0 --schedule linear --learning-rate 3e-4 --out runs/l14/lincentroid_s0   # stopped at 736
# (logs copied to reports/navigation/learner/round4/<name>/, each final policy.npz beside them)
L4=reports/navigation/learner/round4
for m in success_rate success_rate_sampled; do
  multientity compare-runs "linear lr 3e-4 (round 4)=$L4/lin_s1,$L4/lin_s2" \
    "adaptive lr (round 2, Beta mean only)=$L/paper_s1,$L/paper_s2" "linear lr, potential, terminal=$L4/linpot_s1" \
    --metric $m --training-at 200,400,800,1200,1600,2000 --out $L4/recipes_$m.md
done
# the demo's setting for seed 1's final policy (100 episodes):
multientity demo --checkpoint $L4/lin_s1/policy.npz --episodes 100 --no-gif --out runs/l14/demo100

# ---- fifth round (runs/l15): the top curriculum level no longer absorbs (--curriculum-replay: a success at
# ---- level 9 sends the env to a uniformly drawn level); validation also in the demo's setting ----
R5="$R4 --curriculum-replay"
$R5 --seed 1 --out runs/l15/replay_s1      # seeds 1 and 2 at commit c1595e2 (bias gradients as a row sum)
$R5 --seed 2 --out runs/l15/replay_s2
$R5 --seed 0 --out runs/l15/replay_s0      # from commit 7b3df79 on (bias gradients as 1^T dy: other rounding)
# the round-4 centroid run continued to its 1,000 iterations (fresh episodes on resume):
cp -r runs/l14/lincentroid_s0 runs/l15/lincentroid_s0
multientity train centroid --out runs/l15/lincentroid_s0 --resume --iterations 1000
# the final checkpoints: cross-corridor test (200), demo setting (100), zero-shot 6 and 8 robots, both modes
python reports/navigation/evaluate_seeds.py runs/l15/replay_s0 runs/l15/replay_s1 runs/l15/replay_s2 \
  > reports/navigation/learner/round5/evaluate_seeds.md
# round 4's final policies on open terrain with 3 robots and 3 or 4 goals (the forgetting):
multientity demo --checkpoint $L4/lin_s1/policy.npz --goals 3 --episodes 100 --no-gif --out runs/l15/d3
multientity demo --checkpoint $L4/lin_s1/policy.npz --goals 4 --episodes 100 --no-gif --out runs/l15/d4
multientity demo --checkpoint reports/navigation/snapshot_400/policy.npz --goals 4 --episodes 100 --no-gif --out runs/l15/d4_shipped
# the round-5 tables (validation columns of the three seeds, beside round 4):
S=reports/navigation/seed_runs; R5=reports/navigation/learner/round5
for m in success_rate success_rate_sampled; do
  multientity compare-runs "replay (round 5)=$S/gee_s0,$S/gee_s1,$S/gee_s2" "linear lr (round 4)=$L4/lin_s1,$L4/lin_s2" \
    --metric $m --training-at 400,800,1200,1600,2000 --out $R5/recipes_$m.md
done
multientity compare-runs "replay (round 5)=$S/gee_s0,$S/gee_s1,$S/gee_s2" --metric demo_success_rate --out $R5/recipes_demo_success_rate.md
# the runs wrote learning_curves.png before the plot drew the demo-setting column; redrawn with:
for s in 0 1 2; do python -c "from rl.plotting import plot_learning_curves as p; p('$S/gee_s$s/progress.csv', '$S/gee_s$s/learning_curves.png')"; done

# ---- sixth round (runs/s7): concatenation with round 5's recipe; one-robot open-terrain probes ----
R6="$R5 --encoder concat"        # R5 names --encoder gee first; the later flag wins
$R6 --seed 0 --out runs/s7/concat_s0
$R6 --reward-form potential --seed 0 --out runs/s7/concat_pot_s0
# one robot on open terrain, 1 / 2 / 4 goals, 300 iterations, the table's reward (p_*) and the potential form (q_*):
P="multientity train navigation --reward-form paper --terrain open --robots 1 --shaping-metric geodesic --shaping-target matching --iterations 300 --schedule linear --learning-rate 3e-4 --seed 0"
for e in concat gee; do for g in 1 4; do
  $P --encoder $e --goals $g --out runs/s7/p_${e}_g$g
done; done
for e in concat gee; do $P --encoder $e --goals 1 --reward-form potential --out runs/s7/q_${e}_g1; done
$P --encoder concat --goals 4 --reward-form potential --out runs/s7/q_concat_g4
$P --encoder concat --goals 2 --out runs/s7/p_concat_g2
# time spent near a goal before touching it, shipped policy, 20 test episodes:
python reports/navigation/learner/round6/linger.py --episodes 20 > reports/navigation/learner/round6/linger.txt
# concat_s0's final checkpoint on the 200 cross-corridor test episodes (outputs in round6/):
cp runs/s7/concat_s0/{progress.csv,validation.csv,run.json,learning_curves.png,policy.npz} reports/navigation/learner/round6/concat_s0/
python reports/navigation/evaluate_seeds.py reports/navigation/learner/round6/concat_s0 --mean-only --settings "cross-corridor test" \
  > reports/navigation/learner/round6/concat_s0_test.md
# the probe table (progress.csv and run.json of each probe copied to round6/probes/<run>/):
python reports/navigation/learner/round6/probe_table.py > reports/navigation/learner/round6/probes.md

# ---- seventh round (runs/s8): GEE with the potential form on round 5's recipe; can concatenation represent
# ---- the shipped policy (behaviour cloning), and does PPO keep or lose a good concatenation policy? ----
R7="$R5 --reward-form potential"
$R7 --seed 0 --out runs/s8/gee_pot_s0
$R7 --seed 1 --out runs/s8/gee_pot_s1
# behaviour cloning (DAgger) of checkpoints/navigation_gee.npz into a concatenation and a fresh GEE student,
# cross-corridor test setting; writes bc_probe.md/.csv and the students bc_concat.npz, bc_gee.npz:
python reports/navigation/learner/round7/bc_probe.py --out runs/s8/bc
# PPO from the cloned students on the cross-corridor test setting (its value head starts untrained), and
# concatenation from a fresh init on the same setting:
FT="multientity train navigation --reward-form paper --terrain cross_corridor --robots 4 --goals 3 --iterations 300 --validate-every 50 \
    --schedule linear --learning-rate 3e-4 --seed 0"
$FT --encoder concat --init-policy runs/s8/bc/bc_concat.npz --out runs/s8/ft_concat
$FT --encoder gee --init-policy runs/s8/bc/bc_gee.npz --out runs/s8/ft_gee
$FT --encoder concat --out runs/s8/scratch_concat
$FT --encoder gee --out runs/s8/scratch_gee   # the control for scratch_concat
# concatenation seeds 1 and 2 of round 5's recipe (seed 0 ran in round 6); final checkpoints on the test:
$R6 --seed 1 --out runs/s8/concat_s1
$R6 --seed 2 --out runs/s8/concat_s2
R7D=reports/navigation/learner/round7
python reports/navigation/evaluate_seeds.py $R7D/concat_s1 $R7D/concat_s2 --mean-only --settings "cross-corridor test" > $R7D/concat_test.md
multientity compare-runs "concatenation, round 5 recipe=reports/navigation/learner/round6/concat_s0,$R7D/concat_s1,$R7D/concat_s2" \
  "GEE, round 5 recipe=reports/navigation/seed_runs/gee_s0,reports/navigation/seed_runs/gee_s1,reports/navigation/seed_runs/gee_s2" \
  --training-at 400,800,1200,1600,2000 --out $R7D/concat_seeds.md
# the potential form's final checkpoints (outputs in round7/):
python reports/navigation/evaluate_seeds.py runs/s8/gee_pot_s0 runs/s8/gee_pot_s1 --mean-only --settings "cross-corridor test" > $R7D/cross_corridor_test.md
for s in 0 1; do multientity demo --checkpoint runs/s8/gee_pot_s$s/policy.npz --episodes 100 --no-gif --out runs/s8/eval/demo_s$s; done
multientity compare-runs "potential form, round 5 recipe (round 7)=$R7D/gee_pot_s0,$R7D/gee_pot_s1" \
  "table's form, round 5 recipe=reports/navigation/seed_runs/gee_s0,reports/navigation/seed_runs/gee_s1,reports/navigation/seed_runs/gee_s2" \
  --training-at 400,800,1200,1600,2000 --out $R7D/recipes_success_rate.md
multientity compare-runs "potential form (round 7)=$R7D/gee_pot_s0,$R7D/gee_pot_s1" \
  "table's form (round 5)=reports/navigation/seed_runs/gee_s0,reports/navigation/seed_runs/gee_s1,reports/navigation/seed_runs/gee_s2" \
  --metric demo_success_rate --out $R7D/recipes_demo_success_rate.md
multientity compare-runs "PPO from the cloned concatenation=$R7D/ft_concat" "PPO from the cloned GEE=$R7D/ft_gee" \
  "concatenation from scratch=$R7D/scratch_concat" "GEE from scratch=$R7D/scratch_gee" --out $R7D/fixed_setting.md
# curriculum levels, validation goal fractions and demo-setting validation quoted in learner.md:
python reports/navigation/learner/round7/levels.py > reports/navigation/learner/round7/levels.txt
# the soccer mix probe's training figures (docs/soccer.md):
python reports/soccer/probes/summary.py > reports/soccer/probes/summary.txt

# ---- round 8 (session 9): where completion time goes; the centroid's 1.6 m constraint ----
R8D=reports/navigation/learner/round8
python $R8D/paths.py --episodes 30 > $R8D/paths.txt
C8="multientity train centroid --encoder gee --iterations 1000 --schedule linear --learning-rate 3e-4"
$C8 --seed 0 --out runs/s9/centroid_s0                                          # the reward as shipped
$C8 --seed 0 --terminate-on-collision --out runs/s9/centroid_term_s0            # a close pair ends the episode
$C8 --seed 0 --reward-scale collision=-50 --out runs/s9/centroid_col50_s0       # collision x 10
$C8 --seed 1 --reward-scale collision=-50 --out runs/s9/centroid_col50_s1
$C8 --seed 2 --reward-scale collision=-50 --out runs/s9/centroid_col50_s2
# each final checkpoint against the MPC (10 trials, 15 s; copied to $R8D/<run>/compare_mpc.md):
for r in centroid_s0 centroid_term_s0 centroid_col50_s0 centroid_col50_s1 centroid_col50_s2; do
  multientity compare-mpc --checkpoint runs/s9/$r/policy.npz --scaling --no-gif --out runs/s9/cmp_$r; done
python $R8D/centroid_training.py > $R8D/centroid_training.md
python $R8D/centroid_table.py > $R8D/centroid_table.md
# centroid_col50_s0's policy.npz is now checkpoints/centroid_gee.npz; the one shipped before is reports/centroid/previous_450/policy.npz
python $R8D/centroid_failures.py $R8D/centroid_s0/checkpoint_it440.npz $R8D/centroid_s0/policy.npz checkpoints/centroid_gee.npz reports/centroid/previous_450/policy.npz > $R8D/centroid_failures.md   # checkpoint_it440: centroid_s0's checkpoint.npz copied at iteration 440
multientity compare-mpc --update-reports --spread $R8D/centroid_col50_s1/policy.npz $R8D/centroid_col50_s2/policy.npz   # reports/centroid.md from the new checkpoints/centroid_gee.npz, the other two seeds beside it

# ---- part 9 (session 10): a margin in the centroid's collision cost (learner.md "Round 9") ----
R9D=reports/navigation/learner/round9
C9="multientity train centroid --encoder gee --iterations 1000 --schedule linear --learning-rate 3e-4 --reward-scale collision=-50 --collision-margin 0.2"
for s in 0 1 2; do $C9 --seed $s --out runs/s10/centroid_m02_s$s; done
# each final checkpoint against the MPC (copied to $R9D/<run>/compare_mpc.md):
for s in 0 1 2; do multientity compare-mpc --checkpoint runs/s10/centroid_m02_s$s/policy.npz --scaling --no-gif --out runs/s10/cmp_centroid_m02_s$s; done
python $R9D/centroid_recipes.py > $R9D/centroid_recipes.md
python reports/navigation/learner/round8/centroid_failures.py $R9D/centroid_m02_s0/policy.npz $R9D/centroid_m02_s1/policy.npz $R9D/centroid_m02_s2/policy.npz > $R9D/centroid_failures.md

# ---- round 10 (session 14): a second stage from round 5's final checkpoints (learner.md "Round 10") ----
# 300 more iterations from each round-5 seed's final policy (--init-policy: the parameters, a fresh optimizer
# and curriculum), linear lr 1e-4 -> 0, validation every 50; the reward form, the goal range and gamma vary.
R10="multientity train navigation --reward-form paper --encoder gee --terrain curriculum --shaping-metric geodesic --shaping-target matching --validate-every 50 --iterations 300 --schedule linear --learning-rate 1e-4 --curriculum-replay"
# (round 5 seed 0's final policy was checkpoints/navigation_gee.npz when these ran; it is now kept in seed_runs/gee_s0)
INIT0=reports/navigation/seed_runs/gee_s0/policy.npz; INIT1=reports/navigation/seed_runs/gee_s1/policy.npz; INIT2=reports/navigation/seed_runs/gee_s2/policy.npz
for s in 0 1 2; do
  init=INIT$s
  $R10 --reward-form paper --seed $s --init-policy ${!init} --out runs/s14/ft_paper_s$s                  # control: the same reward
  $R10 --reward-form potential --seed $s --init-policy ${!init} --out runs/s14/ft_potential_s$s
  $R10 --reward-form complete --seed $s --init-policy ${!init} --out runs/s14/ft_complete_s$s
  $R10 --reward-form paper --goals 1-5 --seed $s --init-policy ${!init} --out runs/s14/ft_paper_g15_s$s
  $R10 --reward-form potential --goals 1-5 --seed $s --init-policy ${!init} --out runs/s14/ft_potential_g15_s$s
  $R10 --reward-form potential --gamma 0.995 --seed $s --init-policy ${!init} --out runs/s14/ft_potential_gam995_s$s
  $R10 --reward-form potential --gamma 0.998 --seed $s --init-policy ${!init} --out runs/s14/ft_potential_gam998_s$s
done
# the final checkpoints: cross-corridor test (200 episodes) and the demo's setting (100, seeds 0-99):
R10D=reports/navigation/learner/round10
python $R10D/finals.py "round 5 (2,000 its, the table's form)=$INIT0,reports/navigation/seed_runs/gee_s1,reports/navigation/seed_runs/gee_s2" \
  "+300 its, the table's form=runs/s14/ft_paper_s0,runs/s14/ft_paper_s1,runs/s14/ft_paper_s2" \
  "+300 its, potential=runs/s14/ft_potential_s0,runs/s14/ft_potential_s1,runs/s14/ft_potential_s2" \
  "+300 its, complete=runs/s14/ft_complete_s0,runs/s14/ft_complete_s1,runs/s14/ft_complete_s2" \
  "+300 its, the table's form, goals 1-5=runs/s14/ft_paper_g15_s0,runs/s14/ft_paper_g15_s1,runs/s14/ft_paper_g15_s2" \
  "+300 its, potential, goals 1-5=runs/s14/ft_potential_g15_s0,runs/s14/ft_potential_g15_s1,runs/s14/ft_potential_g15_s2" \
  "+300 its, potential, gamma 0.995=runs/s14/ft_potential_gam995_s0,runs/s14/ft_potential_gam995_s1,runs/s14/ft_potential_gam995_s2" \
  "+300 its, potential, gamma 0.998=runs/s14/ft_potential_gam998_s0,runs/s14/ft_potential_gam998_s1,runs/s14/ft_potential_gam998_s2" \
  > $R10D/finals.md
# where the demo setting's failures go (per failed episode: goals reached, last touch, nearest robot to the open goal):
for p in $INIT0 reports/navigation/seed_runs/gee_s1/policy.npz runs/s14/ft_potential_s0/policy.npz runs/s14/ft_potential_gam995_s0/policy.npz \
         runs/s14/ft_potential_s1/policy.npz runs/s14/ft_potential_gam995_s1/policy.npz; do
  python $R10D/demo_failures.py $p; done > $R10D/demo_failures.txt
# the same final checkpoints on 200 demo-setting episodes that chose no recipe (seeds 2000-2199):
python $R10D/finals.py --demo-only --demo-seed 2000 --demo-episodes 200 \
  "round 5=$INIT0,reports/navigation/seed_runs/gee_s1,reports/navigation/seed_runs/gee_s2" \
  "+300 its, potential=runs/s14/ft_potential_s0,runs/s14/ft_potential_s1,runs/s14/ft_potential_s2" \
  "+300 its, potential, gamma 0.995=runs/s14/ft_potential_gam995_s0,runs/s14/ft_potential_gam995_s1,runs/s14/ft_potential_gam995_s2" \
  > $R10D/finals_heldout.md
# validation over the 300 iterations, per recipe (cross-corridor and the demo's setting, 50 episodes each):
A=(); for r in paper potential complete paper_g15 potential_g15 potential_gam995 potential_gam998; do
  A+=("$r=$R10D/ft_${r}_s0,$R10D/ft_${r}_s1,$R10D/ft_${r}_s2"); done
for m in success_rate demo_success_rate; do
  multientity compare-runs "${A[@]}" --metric $m --training-at 100,200,300 --out $R10D/recipes_$m.md; done
# shipped: the gamma-0.995 stage of seed 0 (seed 0 as in every round; the recipe chosen on the tables above)
cp runs/s14/ft_potential_gam995_s0/policy.npz checkpoints/navigation_gee.npz
# reports/navigation/seed_runs_stage2/: the three stage-2 runs (logs; policy.npz of seeds 1 and 2), then
multientity reproduce navigation --update-reports --gee-run reports/navigation/seed_runs_stage2/gee_s0
multientity demo --episodes 100 --no-gif --out runs/s14/demo100        # the demo's setting, seeds 0-99
# time to 90 % for stage 1 (round 5's recipe) with one core per run: seeds 1 and 2 together and nothing else on
# the machine (a 33-minute cap they did not reach: 2,000 iterations took 24 min), then seed 0 alone for 13 minutes
# while a fresh-clone CI run used the other core; the table reads their validation.csv (logs copied to $R10D):
T90="$R4 --curriculum-replay"
$T90 --minutes 33 --seed 1 --out runs/s14/t90_s1 & $T90 --minutes 33 --seed 2 --out runs/s14/t90_s2 & wait
$T90 --minutes 13 --seed 0 --out runs/s14/t90_s0
multientity compare-runs "round 5 recipe, one core per run=$R10D/t90_s0,$R10D/t90_s1,$R10D/t90_s2" --out $R10D/time_to_90.md

# ---- round 11 (session 15): the two-stage recipe in one run (learner.md "Round 11") ----
# (a) the switch at iteration 1,000 of a 2,000-iteration run: stage 1 = round 5's recipe over 1,000 iterations,
#     stage 2 = round 10's stage (potential, gamma 0.995, lr 1e-4 -> 0) over the other 1,000; seeds 0 and 1 side by
#     side, one core each, nothing else running. (Run as the two separate commands, which the one-command form
#     below reproduces bit for bit: tests/test_cli_two_stage.py.)
C11="multientity train navigation --reward-form paper --encoder gee --terrain curriculum --shaping-metric geodesic --shaping-target matching --validate-every 100 --schedule linear --curriculum-replay"
for s in 0 1; do
  ( $C11 --seed $s --iterations 1000 --learning-rate 3e-4 --out runs/s15/ts_s$s/stage1
    $C11 --seed $s --iterations 1000 --learning-rate 1e-4 --reward-form potential --gamma 0.995 \
         --init-policy runs/s15/ts_s$s/stage1/policy.npz --out runs/s15/ts_s$s/stage2 ) &
done; wait
python -c "import pathlib; from multientity.two_stage import merge; [merge(pathlib.Path(f'runs/s15/ts_s{s}')) for s in (0, 1)]"
# (b) the shipped two-stage recipe in one command with stage 1 at half the learning rate (1.5e-4 -> 0, 2,000 its),
#     then round 10's stage 2 (300 its); seeds 0 and 1 side by side, then seed 2
L11="multientity train navigation --reward-form paper --encoder gee --terrain curriculum --shaping-metric geodesic --shaping-target matching --validate-every 100 --iterations 2000 --schedule linear --learning-rate 1.5e-4 --curriculum-replay --stage2-iterations 300 --stage2-reward-form potential --stage2-gamma 0.995 --stage2-learning-rate 1e-4"
$L11 --seed 0 --out runs/s15/lowlr_s0 & $L11 --seed 1 --out runs/s15/lowlr_s1 & wait
#     (both were stopped with SIGTERM at iteration ~1,423 of stage 1, once each had failed to hold 90 %, to free the
#     cores; resumed from their iteration-1,420 checkpoints while a soccer run shared the cores, so their minutes after
#     1,420 run ~1.5x slow; navigation cannot save episodes in flight, so a resume is not bit-identical:)
for s in 0 1; do multientity train navigation --resume --out runs/s15/lowlr_s$s & done; wait
$L11 --seed 2 --out runs/s15/lowlr_s2          # afterwards, beside a soccer run (one core each)
# (c) does averaging the last three snapshots (200 iterations) hold the validation? (offline, on the snapshots of (a), (b))
R11D=reports/navigation/learner/round11
python $R11D/snapshot_average.py runs/s15/ts_s0 runs/s15/ts_s1 runs/s15/lowlr_s0 runs/s15/lowlr_s1 > $R11D/snapshot_average.txt
# (d) completion time: round 10's gamma-0.995 stage with a time cost of 1 per second (reward term `time`)
for s in 0 1 2; do
  $R10 --reward-form potential --gamma 0.995 --reward-scale time=-1 --seed $s --init-policy reports/navigation/seed_runs/gee_s$s/policy.npz \
       --out runs/s15/ft_time1_s$s; done
# the tables: final checkpoints (cross-corridor test 200, demo setting 100) and validation over training
python reports/navigation/learner/round10/finals.py "switch at 1,000 (round 11 a)=runs/s15/ts_s0/stage2,runs/s15/ts_s1/stage2" \
  "round 10 stage 2 + time cost 1 per s=runs/s15/ft_time1_s0,runs/s15/ft_time1_s1,runs/s15/ft_time1_s2" > $R11D/finals.md
python reports/navigation/learner/round10/finals.py "stage 1 at half the learning rate, then stage 2 (round 11 b)=runs/s15/lowlr_s0,runs/s15/lowlr_s1,runs/s15/lowlr_s2" > $R11D/finals_b.md
# (logs copied to $R11D: each folder's stage1/, stage2/ and the merged CSVs; policy.npz of the finals)
multientity compare-runs "round 5 recipe (stage 1 of the shipped one), one core per run=$R10D/t90_s0,$R10D/t90_s1,$R10D/t90_s2" \
  "switch at 1,000 (a)=$R11D/ts_s0,$R11D/ts_s1" "stage 1 at half the learning rate (b)=$R11D/lowlr_s0,$R11D/lowlr_s1,$R11D/lowlr_s2" \
  --every-minutes 5 --out $R11D/recipes_success_rate.md

# ---- round 12 (session 16): the centroid's 1.6 m constraint: who pays for a close pair, episode length, team size ----
# (a) round 8's recipe (collision -50) with --collision-credit own; three seeds side by side on the 2 cores
R12D=reports/navigation/learner/round12
C12="multientity train centroid --encoder gee --iterations 1000 --schedule linear --learning-rate 3e-4 --reward-scale collision=-50 --collision-credit own"
C12T="multientity train centroid --encoder gee --iterations 1000 --schedule linear --learning-rate 3e-4 --reward-scale collision=-50 --time-limit 15"
for s in 0 1 2; do $C12 --seed $s --out runs/s16/centroid_own_s$s & done; wait
for s in 0 1 2; do multientity compare-mpc --checkpoint runs/s16/centroid_own_s$s/policy.npz --scaling --no-gif --out runs/s16/cmp_centroid_own_s$s; done
# (each run's logs, policy.npz and compare_mpc.md (= cmp_centroid_own_sN/centroid.md) copied to $R12D/centroid_own_sN/)
python $R12D/centroid_recipes.py > $R12D/centroid_recipes.md
python reports/navigation/learner/round8/centroid_failures.py $R12D/centroid_own_s0/policy.npz $R12D/centroid_own_s1/policy.npz $R12D/centroid_own_s2/policy.npz > $R12D/centroid_failures.md
# when the constraint breaks (compare-mpc's trials): every final policy of rounds 8, 9 and 12, and a picture of the shipped one's
python $R12D/centroid_when.py reports/centroid/previous_round8/policy.npz reports/navigation/learner/round8/centroid_col50_s{1,2}/policy.npz \
  reports/navigation/learner/round9/centroid_m02_s{0,1,2}/policy.npz $R12D/centroid_own_s{0,1,2}/policy.npz $R12D/centroid_t15_s{0,1,2}/policy.npz \
  > $R12D/centroid_when.md
python $R12D/centroid_start.py reports/centroid/previous_round8/policy.npz $R12D/centroid_start_round8.png
# (b) training episodes of 15 s (compare-mpc's trial length; 45 s before): three times as many starts per agent-step
for s in 0 1 2; do $C12T --seed $s --out runs/s16/centroid_t15_s$s & done; wait
# (c) the same with 1-10 robots in training, so that 10 is a seen count
for s in 0 1 2; do $C12T --robots 1-10 --seed $s --out runs/s16/centroid_t15r10_s$s & done; wait
for r in t15 t15r10; do for s in 0 1 2; do
  multientity compare-mpc --checkpoint runs/s16/centroid_${r}_s$s/policy.npz --scaling --no-gif --out runs/s16/cmp_centroid_${r}_s$s; done; done
python $R12D/centroid_recipes.py > $R12D/centroid_recipes.md

# ---- round 13 (session 17): the centroid: 15-s episodes with 1-8 robots; a collision cost that ramps up ----
R13D=reports/navigation/learner/round13
# (d) round 12 (b) with 1-8 robots in training (10 stays unseen); three seeds side by side on the 2 cores
for s in 0 1 2; do $C12T --robots 1-8 --seed $s --out runs/s17/centroid_t15r8_s$s & done; wait
# (e) round 12 (b) with the collision cost as a ramp: 0 at 2.0 m (the spawn's separation), the full -50 at 1.6 m
C13R="$C12T --collision-margin 0.4 --collision-shape ramp"
for s in 0 1 2; do $C13R --seed $s --out runs/s17/centroid_ramp_s$s & done; wait
for r in t15r8 ramp; do for s in 0 1 2; do
  multientity compare-mpc --checkpoint runs/s17/centroid_${r}_s$s/policy.npz --scaling --no-gif --out runs/s17/cmp_centroid_${r}_s$s; done; done
# (each run's logs, policy.npz and compare_mpc.md (= cmp_centroid_<r>_sN/centroid.md) copied to $R13D/centroid_<r>_sN/)
python $R13D/centroid_recipes.py > $R13D/centroid_recipes.md

# ---- round 14 (session 19): the centroid: a wider ramp (from 2.2 m, margin 0.6) ----
R14D=reports/navigation/learner/round14
C14W="$C12T --collision-margin 0.6 --collision-shape ramp"
for s in 0 1 2; do $C14W --seed $s --out runs/s19/centroid_ramp06_s$s & done; wait
for s in 0 1 2; do
  multientity compare-mpc --checkpoint runs/s19/centroid_ramp06_s$s/policy.npz --scaling --no-gif --out runs/s19/cmp_centroid_ramp06_s$s; done
# (each run's logs, policy.npz and compare_mpc.md (= cmp_centroid_ramp06_sN/centroid.md) copied to $R14D/centroid_ramp06_sN/)
# seeds 3 and 4 of round 13 (e), the shipped recipe, side by side on the 2 cores
for s in 3 4; do $C13R --seed $s --out runs/s19/centroid_ramp_s$s & done; wait
for s in 3 4; do
  multientity compare-mpc --checkpoint runs/s19/centroid_ramp_s$s/policy.npz --scaling --no-gif --out runs/s19/cmp_centroid_ramp_s$s; done
# (copied to $R14D/centroid_ramp_sN/ likewise)
python $R14D/centroid_recipes.py > $R14D/centroid_recipes.md

# ---- round 15 (session 20): the centroid: a neighbour radius at test time only (no training) ----
R15D=reports/navigation/learner/round15
python $R15D/comm_radius.py checkpoints/centroid_gee.npz reports/navigation/learner/round13/centroid_ramp_s{1,2}/policy.npz \
  reports/navigation/learner/round14/centroid_ramp_s{3,4}/policy.npz > $R15D/comm_radius.txt


# ---- round 16 (session 22): rollouts four times larger (64 envs x 64 steps) for navigation, GEE and concatenation ----
# The shipped two-stage recipe with --envs 64 and a quarter of the iterations (the same agent-steps: stage 1
# 500 iterations ~ 5 M agent-steps, stage 2 75 iterations), validation every 25 iterations (the same agent-steps
# apart as every 100 at 16 envs). Six runs side by side on the 2 cores (runs/s22/).
R16D=reports/navigation/learner/round16
R16="multientity train navigation --reward-form paper --terrain curriculum --shaping-metric geodesic --shaping-target matching --validate-every 25 --iterations 500 --envs 64 --schedule linear --learning-rate 3e-4 --curriculum-replay --stage2-iterations 75 --stage2-reward-form potential --stage2-gamma 0.995 --stage2-learning-rate 1e-4"
for enc in gee concat; do for s in 0 1 2; do
  $R16 --encoder $enc --seed $s --out runs/s22/e64_${enc}_s$s > runs/s22/e64_${enc}_s$s.log 2>&1 &
done; done; wait
# (the three concatenation runs were stopped with SIGTERM at stage-1 iteration ~260 of 500, 0 % at every snapshot,
#  to free the cores; each stage1/checkpoint.npz resumes with `multientity train navigation --resume --out runs/s22/e64_concat_sN`)
# the centroid, round 13 (e)'s recipe (shipped) with --envs 64 and a quarter of the iterations (the same agent-steps),
# three seeds, started beside the six navigation runs at a lower priority (nice 10)
C16="multientity train centroid --encoder gee --iterations 250 --envs 64 --schedule linear --learning-rate 3e-4 --reward-scale collision=-50 --time-limit 15 --collision-margin 0.4 --collision-shape ramp"
for s in 0 1 2; do $C16 --seed $s --out runs/s22/c64_ramp_s$s > runs/s22/c64_ramp_s$s.log 2>&1 & done; wait
for s in 0 1 2; do
  multientity compare-mpc --checkpoint runs/s22/c64_ramp_s$s/policy.npz --scaling --no-gif --out runs/s22/cmp_c64_ramp_s$s & done; wait
# (each GEE run's merged logs, stage1/ and stage2/ logs and both stages' final policy.npz copied to $R16D/e64_gee_sN/;
#  the concatenation runs' stage-1 logs to $R16D/e64_concat_sN/stage1/, with learning curves drawn by rl.plotting.plot_learning_curves)
R10D=reports/navigation/learner/round10; R7D=reports/navigation/learner/round7
multientity compare-runs "round 5 recipe (stage 1 of the shipped one), 16 envs, one core per run=$R10D/t90_s0,$R10D/t90_s1,$R10D/t90_s2" \
  "64 envs, both stages (round 16)=$R16D/e64_gee_s0,$R16D/e64_gee_s1,$R16D/e64_gee_s2" --every-minutes 5 --out $R16D/recipes_success_rate.md
multientity compare-runs "concatenation, 16 envs (rounds 6-7)=reports/navigation/learner/round6/concat_s0,$R7D/concat_s1,$R7D/concat_s2" \
  "concatenation, 64 envs, stopped at ~2.6 M agent-steps (round 16)=$R16D/e64_concat_s0/stage1,$R16D/e64_concat_s1/stage1,$R16D/e64_concat_s2/stage1" \
  --out $R16D/concat_success_rate.md
python reports/navigation/learner/round10/finals.py \
  "64 envs: stage 1 (500 its)=$R16D/e64_gee_s0/stage1,$R16D/e64_gee_s1/stage1,$R16D/e64_gee_s2/stage1" \
  "64 envs: + stage 2 (75 its)=$R16D/e64_gee_s0,$R16D/e64_gee_s1,$R16D/e64_gee_s2" > $R16D/finals.md
python reports/navigation/evaluate_seeds.py $R16D/e64_gee_s0 $R16D/e64_gee_s1 $R16D/e64_gee_s2 --mean-only \
  --settings "zero-shot 6 robots,zero-shot 8 robots" > $R16D/zero_shot.md
# (each centroid run's logs, policy.npz and compare_mpc.md (= cmp_c64_ramp_sN/centroid.md) copied to $R16D/centroid_c64_sN/)
python $R16D/centroid_recipes.py > $R16D/centroid_recipes.md
# (b) 64 envs with 16 minibatches per epoch (the 16-env recipe's minibatch size and gradient steps per agent-step),
#     seeds 0 and 1 side by side, one core each, nothing else running
for s in 0 1; do
  $R16 --encoder gee --num-mini-batches 16 --seed $s --out runs/s22/e64mb16_gee_s$s > runs/s22/e64mb16_gee_s$s.log 2>&1 &
done; wait
# (logs and both stages' policy.npz copied to $R16D/e64mb16_gee_sN/ as above)
python reports/navigation/learner/round10/finals.py \
  "64 envs, 16 minibatches: stage 1 (500 its)=$R16D/e64mb16_gee_s0/stage1,$R16D/e64mb16_gee_s1/stage1" \
  "64 envs, 16 minibatches: + stage 2 (75 its)=$R16D/e64mb16_gee_s0,$R16D/e64mb16_gee_s1" > $R16D/finals_mb16.md
python reports/navigation/evaluate_seeds.py $R16D/e64mb16_gee_s0 $R16D/e64mb16_gee_s1 --mean-only \
  --settings "zero-shot 6 robots,zero-shot 8 robots" > $R16D/zero_shot_mb16.md
# the validation table again, with (b):
multientity compare-runs "round 5 recipe (stage 1 of the shipped one), 16 envs, one core per run=$R10D/t90_s0,$R10D/t90_s1,$R10D/t90_s2" \
  "64 envs, both stages (round 16)=$R16D/e64_gee_s0,$R16D/e64_gee_s1,$R16D/e64_gee_s2" \
  "64 envs, 16 minibatches, both stages, one core per run (round 16 b)=$R16D/e64mb16_gee_s0,$R16D/e64mb16_gee_s1" \
  --every-minutes 5 --out $R16D/recipes_success_rate.md
# seed 2 of (b), started at the end of session 22 (its partial stage-1 logs, committed then, were replaced by the finished run):
$R16 --encoder gee --num-mini-batches 16 --seed 2 --out runs/s22/e64mb16_gee_s2 > runs/s22/e64mb16_gee_s2.log 2>&1
# (session 23) the session ended during its stage 2, which had no checkpoint yet; --resume runs stage 2 afresh
#  from stage 1's final policy (train.log = both logs):
multientity train navigation --out runs/s22/e64mb16_gee_s2 --resume > runs/s22/e64mb16_gee_s2_resume.log 2>&1
# (logs and both stages' policy.npz copied to $R16D/e64mb16_gee_s2/; the tables above rerun with all three seeds:)
multientity compare-runs "round 5 recipe (stage 1 of the shipped one), 16 envs, one core per run=$R10D/t90_s0,$R10D/t90_s1,$R10D/t90_s2" \
  "64 envs, both stages (round 16)=$R16D/e64_gee_s0,$R16D/e64_gee_s1,$R16D/e64_gee_s2" \
  "64 envs, 16 minibatches, both stages, one core per run (round 16 b)=$R16D/e64mb16_gee_s0,$R16D/e64mb16_gee_s1,$R16D/e64mb16_gee_s2" \
  --every-minutes 5 --out $R16D/recipes_success_rate.md
python reports/navigation/learner/round10/finals.py \
  "64 envs, 16 minibatches: stage 1 (500 its)=$R16D/e64mb16_gee_s0/stage1,$R16D/e64mb16_gee_s1/stage1,$R16D/e64mb16_gee_s2/stage1" \
  "64 envs, 16 minibatches: + stage 2 (75 its)=$R16D/e64mb16_gee_s0,$R16D/e64mb16_gee_s1,$R16D/e64mb16_gee_s2" > $R16D/finals_mb16.md
python reports/navigation/evaluate_seeds.py $R16D/e64mb16_gee_s0 $R16D/e64mb16_gee_s1 $R16D/e64mb16_gee_s2 --mean-only \
  --settings "zero-shot 6 robots,zero-shot 8 robots" > $R16D/zero_shot_mb16.md
for s in 0 1 2; do python reports/navigation/learner/round10/demo_failures.py $R16D/e64mb16_gee_s$s/policy.npz; done > $R16D/demo_failures_mb16.txt
multientity render $R16D/e64mb16_gee_s0/policy.npz --terrain open --robots 3 --goals 5 --seed 1 --out runs/s23/demo_fail_s0_ep1.gif
# (demo_failure_s0_episode1.png: nine evenly spaced frames of that GIF, at half size)

# ---- part 17 (session 23, runs in runs/s23/): round 16 (b)'s stage 2 twice as long; concatenation with four times the budget
R17D=reports/navigation/learner/round17
# stage 2 alone, from each seed's stage-1 final policy, 150 iterations (s2long_mb16_sN), then 300 (s2x4_mb16_sN)
for run in s2long:150 s2x4:300; do name=${run%%:*}; its=${run##*:}
  for s in 0 1 2; do
    multientity train navigation --reward-form paper --terrain curriculum --shaping-metric geodesic --shaping-target matching \
      --envs 64 --schedule linear --curriculum-replay --num-mini-batches 16 --validate-every 25 \
      --reward-form potential --gamma 0.995 --learning-rate 1e-4 --iterations $its --seed $s \
      --init-policy $R16D/e64mb16_gee_s$s/stage1/policy.npz --out runs/s23/${name}_mb16_s$s > runs/s23/${name}_mb16_s$s.log 2>&1
  done
done
$R16 --iterations 2000 --validate-every 50 --encoder concat --num-mini-batches 16 --seed 0 \
  --out runs/s23/e64mb16_concat_long_s0 > runs/s23/e64mb16_concat_long_s0.log 2>&1
# the centroid with (b)'s batch shape (64 envs, 16 minibatches), seeds 0-2 (seed 0 first, then 1 and 2 side by side)
C17="multientity train centroid --encoder gee --iterations 250 --envs 64 --num-mini-batches 16 --schedule linear --learning-rate 3e-4 --reward-scale collision=-50 --time-limit 15 --collision-margin 0.4 --collision-shape ramp"
for s in 0 1 2; do
  $C17 --seed $s --out runs/s23/c64mb16_ramp_s$s > runs/s23/c64mb16_ramp_s$s.log 2>&1
  multientity compare-mpc --checkpoint runs/s23/c64mb16_ramp_s$s/policy.npz --scaling --no-gif --out runs/s23/cmp_c64mb16_ramp_s$s
done
# (logs, policy.npz and compare_mpc.md (= cmp_c64mb16_ramp_sN/centroid.md) copied to $R17D/centroid_c64mb16_sN/)
python $R17D/centroid_recipes.py > $R17D/centroid_recipes.md
# the finals of the three stage-2 lengths:
# (each run's logs and policy.npz copied to $R17D/s2long_mb16_sN/ and $R17D/s2x4_mb16_sN/)
python reports/navigation/learner/round10/finals.py \
  "64 envs, 16 minibatches: + stage 2 (75 its; round 16 b)=$R16D/e64mb16_gee_s0,$R16D/e64mb16_gee_s1,$R16D/e64mb16_gee_s2" \
  "64 envs, 16 minibatches: + stage 2 of 150 its=$R17D/s2long_mb16_s0,$R17D/s2long_mb16_s1,$R17D/s2long_mb16_s2" \
  "64 envs, 16 minibatches: + stage 2 of 300 its=$R17D/s2x4_mb16_s0,$R17D/s2x4_mb16_s1,$R17D/s2x4_mb16_s2" > $R17D/finals_s2long.md
# (the concatenation run's merged logs, stage1/ and stage2/ logs and both stages' final policy.npz copied to $R17D/e64mb16_concat_long_s0/)
python reports/navigation/evaluate_seeds.py $R17D/e64mb16_concat_long_s0/stage1 $R17D/e64mb16_concat_long_s0 --mean-only \
  --settings "cross-corridor test" > $R17D/concat_long_test.md
multientity compare-runs "concatenation, 16 envs (rounds 6-7)=reports/navigation/learner/round6/concat_s0,$R7D/concat_s1,$R7D/concat_s2" \
  "concatenation, 64 envs, stopped at ~2.6 M agent-steps (round 16)=$R16D/e64_concat_s0/stage1,$R16D/e64_concat_s1/stage1,$R16D/e64_concat_s2/stage1" \
  "concatenation, 64 envs, 16 minibatches, 2,000 + 75 its (round 17)=$R17D/e64mb16_concat_long_s0" \
  --out $R17D/concat_success_rate.md

# ---- part 18 (session 24, runs in runs/s24/): concatenation with the 20 M budget, seeds 1 and 2; the GEE with the same budget
R18D=reports/navigation/learner/round18
for s in 1 2; do
  $R16 --iterations 2000 --validate-every 50 --encoder concat --num-mini-batches 16 --seed $s \
    --out runs/s24/e64mb16_concat_long_s$s > runs/s24/e64mb16_concat_long_s$s.log 2>&1 &
done
$R16 --iterations 2000 --validate-every 50 --encoder gee --num-mini-batches 16 --seed 0 \
  --out runs/s24/e64mb16_gee_long_s0 > runs/s24/e64mb16_gee_long_s0.log 2>&1 &
wait
# (the GEE run started ~10 min after the others, at nice 5; ~20 min in, the concatenation runs were reniced
#  to 10, so from then on the GEE run had about one core and the two concatenation runs shared the other;
#  each run's merged logs, stage1/ and stage2/ logs and both stages' final policy.npz copied to $R18D/<run>/)
python reports/navigation/evaluate_seeds.py $R17D/e64mb16_concat_long_s0/stage1 $R18D/e64mb16_concat_long_s1/stage1 $R18D/e64mb16_concat_long_s2/stage1 \
  $R17D/e64mb16_concat_long_s0 $R18D/e64mb16_concat_long_s1 $R18D/e64mb16_concat_long_s2 --mean-only \
  --settings "cross-corridor test" > $R18D/concat_long_test.md
python reports/navigation/evaluate_seeds.py $R18D/e64mb16_gee_long_s0/stage1 $R18D/e64mb16_gee_long_s0 --mean-only \
  --settings "cross-corridor test" > $R18D/gee_long_test.md
python reports/navigation/learner/round18/windows.py $R18D/e64mb16_gee_long_s0 --window 250 > $R18D/windows_gee_long.md
python reports/navigation/learner/round18/windows.py $R17D/e64mb16_concat_long_s0 $R18D/e64mb16_concat_long_s1 $R18D/e64mb16_concat_long_s2 \
  --window 250 > $R18D/windows_concat_long.md
python reports/navigation/learner/round10/demo_failures.py $R18D/e64mb16_gee_long_s0/stage1/policy.npz \
  --terrain cross_corridor --robots 4 --goals 3 --seed 1000 --episodes 50 > $R18D/gee_long_failures.txt
multientity compare-runs "GEE, 64 envs, 16 minibatches, 500 + 75 its (round 16 b)=$R16D/e64mb16_gee_s0,$R16D/e64mb16_gee_s1,$R16D/e64mb16_gee_s2" \
  "GEE, 2,000 + 75 its=$R18D/e64mb16_gee_long_s0" \
  "concatenation, 2,000 + 75 its (rounds 17-18)=$R17D/e64mb16_concat_long_s0,$R18D/e64mb16_concat_long_s1,$R18D/e64mb16_concat_long_s2" \
  --out $R18D/equal_budget_success_rate.md
python reports/navigation/learner/round18/batched_vs_one.py checkpoints/navigation_concat.npz > $R18D/batched_vs_one.txt
# shipped: $R17D/e64mb16_concat_long_s0/stage1/policy.npz -> checkpoints/navigation_concat.npz; the three seeds' stage1/
# logs (and policy.npz for seeds 1, 2) -> reports/navigation/seed_runs_stage2/concat_sN/; the report:
multientity reproduce navigation --update-reports --gee-run reports/navigation/seed_runs_stage2/gee_s0 \
  --concat-run reports/navigation/seed_runs_stage2/concat_s0

# ---- part 19 (session 25, runs in runs/s25/): loophole-free rewards with the 20 M budget (GEE, seeds 0 and 1):
# the potential form from scratch, and the capped form (the table's wage, at most 1 s of it per goal)
R19D=reports/navigation/learner/round19
for form in potential capped; do for s in 0 1; do
  $R16 --iterations 2000 --validate-every 50 --encoder gee --num-mini-batches 16 --reward-form $form --seed $s \
    --out runs/s25/e64mb16_gee_${form:0:3}_long_s$s > runs/s25/e64mb16_gee_${form:0:3}_long_s$s.log 2>&1 &
done; done; wait
# (the two potential runs started first; the capped runs ~17 min later at nice 10, so they ran mostly after them;
#  capped seed 1 was stopped at iteration ~100 to free its core for potential seed 2, started then at nice 10:
$R16 --iterations 2000 --validate-every 50 --encoder gee --num-mini-batches 16 --reward-form potential --seed 2 \
  --out runs/s25/e64mb16_gee_pot_long_s2 > runs/s25/e64mb16_gee_pot_long_s2.log 2>&1 &
#  each finished run's merged logs, stage1/ and stage2/ logs and both stages' final policy.npz copied to $R19D/<run>/)
# (at the session's end potential seed 2 was stopped with SIGTERM at stage-1 iteration 1,877 and capped seed 0 in its
#  stage 2 at iteration 5; seed 2's logs and stage1/checkpoint.npz are in $R19D/unfinished/ -- to finish it, copy that
#  folder to runs/ and run `multientity train navigation --resume --out runs/<copy>`; capped seed 0's stage 1 -> $R19D/)
python reports/navigation/evaluate_seeds.py $R19D/e64mb16_gee_cap_long_s0/stage1 --mean-only > $R19D/cap_long_test.md
python reports/navigation/learner/round18/windows.py $R19D/e64mb16_gee_cap_long_s0 --window 250 > $R19D/windows_cap_long.md
python reports/navigation/evaluate_seeds.py $R19D/e64mb16_gee_pot_long_s0/stage1 $R19D/e64mb16_gee_pot_long_s1/stage1 \
  $R19D/e64mb16_gee_pot_long_s0 $R19D/e64mb16_gee_pot_long_s1 --mean-only > $R19D/pot_long_test.md
python reports/navigation/learner/round18/windows.py $R18D/e64mb16_gee_long_s0 $R19D/e64mb16_gee_pot_long_s0 \
  $R19D/e64mb16_gee_pot_long_s1 $R19D/unfinished/e64mb16_gee_pot_long_s2 --window 250 > $R19D/windows_pot_long.md
multientity compare-runs "GEE, the table's form, 2,000 + 75 its (round 18)=$R18D/e64mb16_gee_long_s0" \
  "GEE, the potential form, 2,000 + 75 its (seed 2 stopped at 1,877)=$R19D/e64mb16_gee_pot_long_s0,$R19D/e64mb16_gee_pot_long_s1,$R19D/unfinished/e64mb16_gee_pot_long_s2/stage1" \
  "GEE, the capped form, stage 1 (2,000 its)=$R19D/e64mb16_gee_cap_long_s0/stage1" --out $R19D/loophole_free_success_rate.md

# ---- part 20 (session 26, runs in runs/s26/; this machine ran about three times slower than session 25's, so
# no minute figure of this part compares with earlier parts): potential seed 2 finished from round 19's
# unfinished checkpoint, and the capped form's seeds 1 and 2 (round 19's command)
R20D=reports/navigation/learner/round20
cp -r $R19D/unfinished/e64mb16_gee_pot_long_s2 runs/s26/
multientity train navigation --resume --out runs/s26/e64mb16_gee_pot_long_s2 > runs/s26/e64mb16_gee_pot_long_s2.resume.log 2>&1 &
for s in 1 2; do
  nice -n 5 $R16 --iterations 2000 --validate-every 50 --encoder gee --num-mini-batches 16 --reward-form capped --seed $s \
    --out runs/s26/e64mb16_gee_cap_long_s$s > runs/s26/e64mb16_gee_cap_long_s$s.log 2>&1 &
done
wait %1
# (potential seed 2's logs, its stage-1 final and its stage-2 final policy.npz copied to $R20D/e64mb16_gee_pot_long_s2/,
#  train.log = round 19's log, then the resumed run's)
python reports/navigation/evaluate_seeds.py $R20D/e64mb16_gee_pot_long_s2/stage1 $R20D/e64mb16_gee_pot_long_s2 \
  --mean-only > $R20D/pot_long_s2_test.md
# (session 26's machine was shut down before its capped runs finished, and runs/ went with it; session 27
#  ran the same two commands again, on a machine as fast as session 25's, side by side on its 2 cores:)
for s in 1 2; do
  nice -n 5 $R16 --iterations 2000 --validate-every 50 --encoder gee --num-mini-batches 16 --reward-form capped --seed $s \
    --out runs/s27/e64mb16_gee_cap_long_s$s > runs/s27/e64mb16_gee_cap_long_s$s.log 2>&1 &
done; wait
# capped seed 0's stage 2 (round 19 stopped it after 5 iterations), run again from stage 1's final policy:
cp -r $R19D/e64mb16_gee_cap_long_s0 runs/s27/
multientity train navigation --resume --out runs/s27/e64mb16_gee_cap_long_s0 > runs/s27/e64mb16_gee_cap_long_s0.stage2.log 2>&1
# (each capped run's merged logs, stage1/ (seeds 1, 2) and stage2/ logs and final policy.npz copied to
#  reports/navigation/seed_runs_capped/gee_sN/, train.log = the command's output; seed 0's final policy.npz is
#  checkpoints/navigation_gee.npz, and the policy shipped before it moved to seed_runs_stage2/gee_s0/policy.npz)
SR=reports/navigation/seed_runs_capped
python reports/navigation/evaluate_seeds.py $SR/gee_s1/stage1 $SR/gee_s2/stage1 $SR/gee_s1 $SR/gee_s2 \
  --mean-only > $R20D/cap_long_s12_test.md
python reports/navigation/evaluate_seeds.py checkpoints/navigation_gee.npz --mean-only > $R20D/cap_long_s0_stage2_test.md
python reports/navigation/learner/round18/windows.py $R19D/e64mb16_gee_cap_long_s0 $SR/gee_s1 $SR/gee_s2 \
  --window 250 > $R20D/windows_cap_long.md
python reports/navigation/learner/round18/windows.py $R20D/e64mb16_gee_pot_long_s2 --window 250 > $R20D/windows_pot_long_s2.md
multientity compare-runs "GEE, the table's form, 2,000 + 75 its (round 18)=$R18D/e64mb16_gee_long_s0" \
  "GEE, the potential form, 2,000 + 75 its (rounds 19-20)=$R19D/e64mb16_gee_pot_long_s0,$R19D/e64mb16_gee_pot_long_s1,$R20D/e64mb16_gee_pot_long_s2" \
  "GEE, the capped form, 2,000 + 75 its (rounds 19-20)=$SR/gee_s0,$SR/gee_s1,$SR/gee_s2" --out $R20D/loophole_free_success_rate.md
# the report of the shipped pair (GEE: capped seed 0; concatenation: round 17's table's-form seed 0):
multientity reproduce navigation --update-reports --gee-run $SR/gee_s0 --concat-run reports/navigation/seed_runs_stage2/concat_s0 \
  --seed-runs $SR --concat-seed-runs reports/navigation/seed_runs_stage2
multientity demo --episodes 100 --no-gif
# concatenation with the capped form and the same budget (seed 0 started 20 min after the GEE runs, at nice 10,
# reniced to 5 when they ended; seed 1 started then, at nice 5, and was reniced to 15 after 10 minutes, so that
# seed 0 would finish in the session; seed 1 was stopped with SIGTERM at iteration 1,100):
for s in 0 1; do
  nice -n 5 $R16 --iterations 2000 --validate-every 50 --encoder concat --num-mini-batches 16 --reward-form capped --seed $s \
    --out runs/s27/e64mb16_concat_cap_long_s$s > runs/s27/e64mb16_concat_cap_long_s$s.log 2>&1 &
done; wait
# (seed 0's merged logs, stage1/ and stage2/ logs and both stages' final policy.npz copied to
#  $R20D/e64mb16_concat_cap_long_s0/; seed 1's logs and stage1/checkpoint.npz to $R20D/unfinished/ -- to finish it,
#  copy that folder to runs/ and run `multientity train navigation --resume --out runs/<copy>`)
python reports/navigation/evaluate_seeds.py $R20D/e64mb16_concat_cap_long_s0/stage1 $R20D/e64mb16_concat_cap_long_s0 \
  --mean-only --settings "cross-corridor test" > $R20D/concat_cap_long_s0_test.md
python reports/navigation/learner/round18/windows.py $R17D/e64mb16_concat_long_s0 $R20D/e64mb16_concat_cap_long_s0 \
  --window 250 > $R20D/windows_concat_cap_long.md

# ---- part 21 (session 28, runs in runs/s28/) ----
R21D=reports/navigation/learner/round21
# where the completion time goes (tested helpers: tests/test_completion_gap.py); ~10 min each on one core
SR=reports/navigation/seed_runs_capped
python reports/navigation/completion_gap.py checkpoints/navigation_gee.npz $SR/gee_s1 $SR/gee_s2 --episodes 100 \
  --figure $R21D/completion_gap_paths.png > $R21D/completion_gap.md
python reports/navigation/completion_gap.py checkpoints/navigation_gee.npz --robots 8 --episodes 100 \
  > $R21D/completion_gap_8_robots.md
python reports/navigation/completion_gap.py reports/navigation/seed_runs_stage2/gee_s0 reports/navigation/seed_runs_stage2/gee_s1 \
  reports/navigation/seed_runs_stage2/gee_s2 --episodes 100 > $R21D/completion_gap_previous_recipe.md
# concatenation with the capped form: seed 1 finished from round 20's checkpoint (iteration 1,100), seed 2 from the
# start (round 20's command); three other runs shared the 2 cores with them, so their minutes compare with nothing
cp -r $R20D/unfinished/e64mb16_concat_cap_long_s1 runs/s28/
nice -n 5 multientity train navigation --resume --out runs/s28/e64mb16_concat_cap_long_s1 \
  > runs/s28/e64mb16_concat_cap_long_s1.resume.log 2>&1 &
nice -n 5 $R16 --iterations 2000 --validate-every 50 --encoder concat --num-mini-batches 16 --reward-form capped --seed 2 \
  --out runs/s28/e64mb16_concat_cap_long_s2 > runs/s28/e64mb16_concat_cap_long_s2.log 2>&1 &
# the capped form with round 16 (b)'s 5 M budget (500 + 75 its; seed 0 beside the two runs above, seeds 1 and 2 each
# started when a run ended)
for s in 0 1 2; do
  nice -n 5 $R16 --encoder gee --num-mini-batches 16 --reward-form capped --seed $s \
    --out runs/s28/e64mb16_gee_cap_s$s > runs/s28/e64mb16_gee_cap_s$s.log 2>&1
done
# (each run's merged logs, stage1/ and stage2/ logs and both stages' final policy.npz copied to $R21D/<run>/;
#  concatenation seed 1's train.log = round 20's log, then the resumed run's)
python reports/navigation/evaluate_seeds.py $R21D/e64mb16_concat_cap_long_s1/stage1 $R21D/e64mb16_concat_cap_long_s1 \
  --mean-only --settings "cross-corridor test" > $R21D/concat_cap_long_s1_test.md
for s in 0 1 2; do   # (run on the runs/s28 folders, as the tables name them; $R21D holds byte-identical copies of their policies)
  python reports/navigation/evaluate_seeds.py runs/s28/e64mb16_gee_cap_s$s/stage1 runs/s28/e64mb16_gee_cap_s$s \
    --mean-only > $R21D/cap_s${s}_test.md
done
multientity compare-runs "GEE, capped, 2,000 + 75 its (rounds 19-20)=$SR/gee_s0,$SR/gee_s1,$SR/gee_s2" \
  "GEE, capped, 500 + 75 its (round 21)=$R21D/e64mb16_gee_cap_s0,$R21D/e64mb16_gee_cap_s1,$R21D/e64mb16_gee_cap_s2" \
  "GEE, the table's form, 500 + 75 its (round 16 b)=$R16D/e64mb16_gee_s0,$R16D/e64mb16_gee_s1,$R16D/e64mb16_gee_s2" \
  --every-minutes 5 --out $R21D/capped_budgets_success_rate.md
# (concatenation seed 2's merged logs, stage1/ and stage2/ logs and both stages' final policy.npz copied to
#  $R21D/e64mb16_concat_cap_long_s2/, train.log = the command's output)
python reports/navigation/evaluate_seeds.py $R21D/e64mb16_concat_cap_long_s2/stage1 $R21D/e64mb16_concat_cap_long_s2 \
  --mean-only --settings "cross-corridor test" > $R21D/concat_cap_long_s2_test.md
SS=reports/navigation/seed_runs_stage2
python reports/navigation/learner/round18/windows.py $SS/concat_s0 $SS/concat_s1 $SS/concat_s2 \
  $R20D/e64mb16_concat_cap_long_s0 $R21D/e64mb16_concat_cap_long_s1 $R21D/e64mb16_concat_cap_long_s2 \
  --window 250 > $R21D/windows_concat_cap_long.md
# the report regenerated with round 21's observations text (same policies and command as part 20)
multientity reproduce navigation --update-reports --gee-run $SR/gee_s0 --concat-run $SS/concat_s0 \
  --seed-runs $SR --concat-seed-runs $SS

# ---- round 22 (session 29): each robot its own progress shaping; the centroid with a neighbour radius in training ----
R22D=reports/navigation/learner/round22
mkdir -p runs/s29
# (a) navigation: the shipped recipe (rounds 19-20) with --shaping-credit own, three seeds side by side on the 2 cores
#     (with the three centroid runs below for their first half hour); stopped at iterations 345-350 of 2,000, since
#     they would not have finished within the session (their logs: $R22D/own_2000_stopped_s<k>/)
OWN="multientity train navigation --reward-form capped --terrain curriculum --shaping-metric geodesic \
  --shaping-target matching --shaping-credit own --envs 64 --num-mini-batches 16 --schedule linear \
  --learning-rate 3e-4 --curriculum-replay --validate-every 50 --encoder gee --stage2-iterations 75 \
  --stage2-reward-form potential --stage2-gamma 0.995 --stage2-learning-rate 1e-4"
for s in 0 1 2; do
  $OWN --iterations 2000 --seed $s --out runs/s29/own_s$s > runs/s29/own_s$s.log 2>&1 &
done
# (b) centroid: round 13 (e)'s recipe (shipped) with a 4 m neighbour radius in training (and so in every evaluation)
for s in 0 1 2; do
  $C13R --comm-radius 4 --seed $s --out runs/s29/centroid_ramp_r4_s$s > runs/s29/centroid_ramp_r4_s$s.log 2>&1 &
done
wait
for s in 0 1 2; do
  multientity compare-mpc --checkpoint runs/s29/centroid_ramp_r4_s$s/policy.npz --scaling --no-gif \
    --out runs/s29/cmp_centroid_ramp_r4_s$s
done
# (each run's logs, policy.npz and compare_mpc.md (= cmp_centroid_ramp_r4_sN/centroid.md) copied to
#  $R22D/centroid_ramp_r4_sN/)
python $R22D/centroid_recipes.py > $R22D/centroid_recipes.md
# (a') the same with half the iterations (1,000 + 75, about 10 M agent-steps), from the start, three seeds side by side
for s in 0 1 2; do
  $OWN --iterations 1000 --seed $s --out runs/s29/own1000_s$s > runs/s29/own1000_s$s.log 2>&1 &
done
wait
# (the three runs' merged logs, stage1/ and stage2/ logs and both stages' final policy.npz copied to $R22D/own1000_s<k>/)
for s in 0 1 2; do
  python reports/navigation/evaluate_seeds.py $R22D/own1000_s$s/stage1 $R22D/own1000_s$s --mean-only \
    > $R22D/own1000_s${s}_test.md
done
SR=reports/navigation/seed_runs_capped
python $R22D/validation_completion.py "capped, team credit (rounds 19-20, shipped)=$SR/gee_s0,$SR/gee_s1,$SR/gee_s2" \
  "capped, own credit, 2,000 its (stopped)=$R22D/own_2000_stopped_s0,$R22D/own_2000_stopped_s1,$R22D/own_2000_stopped_s2" \
  "capped, own credit, 1,000 its=$R22D/own1000_s0,$R22D/own1000_s1,$R22D/own1000_s2" --window 50 \
  > $R22D/validation_completion.md
python reports/navigation/completion_gap.py checkpoints/navigation_gee.npz $R22D/own1000_s0 $R22D/own1000_s1 \
  $R22D/own1000_s2 --episodes 30 > $R22D/completion_gap.md
python $R22D/matching_stability.py checkpoints/navigation_gee.npz $R22D/own1000_s0/policy.npz \
  $R22D/own1000_s1/policy.npz $R22D/own1000_s2/policy.npz --episodes 20 > $R22D/matching_stability.md
multientity compare-runs "GEE, capped, team credit, 2,000 + 75 its (rounds 19-20, shipped)=$SR/gee_s0,$SR/gee_s1,$SR/gee_s2" \
  "GEE, capped, own credit, 1,000 + 75 its (round 22)=$R22D/own1000_s0,$R22D/own1000_s1,$R22D/own1000_s2" \
  --every-minutes 5 --out $R22D/credit_success_rate.md

# ---- round 23 (session 30): the own credit with the matching held until a robot's goal is reached ----
R23D=reports/navigation/learner/round23
mkdir -p runs/s30
# round 22 (a')'s command with --shaping-target matching_held in place of matching, three seeds side by side on the
# 2 cores (with the soccer kick probes of reports/soccer/probes/README.md beside them)
HELD=$(echo "$OWN" | sed 's/--shaping-target matching /--shaping-target matching_held /')
for s in 0 1 2; do
  $HELD --iterations 1000 --seed $s --out runs/s30/held1000_s$s > runs/s30/held1000_s$s.log 2>&1 &
done
wait
# (the three runs' merged logs, stage1/ and stage2/ logs and both stages' final policy.npz copied to $R23D/held1000_s<k>/)
for s in 0 1 2; do
  python reports/navigation/evaluate_seeds.py $R23D/held1000_s$s/stage1 $R23D/held1000_s$s --mean-only \
    > $R23D/held1000_s${s}_test.md
done
SR=reports/navigation/seed_runs_capped
python $R22D/validation_completion.py "capped, team credit (rounds 19-20, shipped)=$SR/gee_s0,$SR/gee_s1,$SR/gee_s2" \
  "capped, own credit, 1,000 its (round 22)=$R22D/own1000_s0,$R22D/own1000_s1,$R22D/own1000_s2" \
  "capped, own credit, held matching, 1,000 its (round 23)=$R23D/held1000_s0,$R23D/held1000_s1,$R23D/held1000_s2" \
  --window 50 > $R23D/validation_completion.md
multientity compare-runs "GEE, capped, team credit, 2,000 + 75 its (rounds 19-20, shipped)=$SR/gee_s0,$SR/gee_s1,$SR/gee_s2" \
  "GEE, capped, own credit, 1,000 + 75 its (round 22)=$R22D/own1000_s0,$R22D/own1000_s1,$R22D/own1000_s2" \
  "GEE, capped, own credit, held matching, 1,000 + 75 its (round 23)=$R23D/held1000_s0,$R23D/held1000_s1,$R23D/held1000_s2" \
  --every-minutes 5 --out $R23D/held_success_rate.md
python reports/navigation/completion_gap.py $R23D/held1000_s0 $R23D/held1000_s1 $R23D/held1000_s2 --episodes 30 \
  > $R23D/completion_gap.md
