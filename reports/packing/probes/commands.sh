# Packing reward and time-out probes (seed 0 unless named), each stopped by hand once clearly behind:
multientity train packing --reward-form complete --no-bootstrap-time-outs --iterations 1500 --validate-every 100 --seed 0 --out runs/l13/packc_s0   # stopped at 185
multientity train packing --reward-form complete --no-bootstrap-time-outs --iterations 1500 --validate-every 100 --seed 1 --out runs/l13/packc_s1   # stopped at 186
multientity train packing --reward-form offset --no-bootstrap-time-outs --iterations 1500 --validate-every 100 --seed 0 --out runs/l13/packo_s0     # stopped at 295
multientity train packing --reward-form paper --no-bootstrap-time-outs --iterations 1500 --validate-every 100 --seed 0 --out runs/l13/packpt_s0     # stopped at 226
multientity train packing --reward-form potential --no-bootstrap-time-outs --iterations 1500 --validate-every 100 --seed 0 --out runs/l13/packp_s0  # stopped at 226
# (logs copied to reports/packing/probes/<run>/); the table of reports/packing/README.md:
P=reports/packing/probes
multientity compare-runs "table's reward, bootstrapped (first run)=reports/packing/first_run" \
  "potential, bootstrapped (shipped recipe)=reports/packing/runs/packpb_s0" "potential, terminal=$P/packp_s0" \
  "table's reward, terminal=$P/packpt_s0" "complete, terminal=$P/packc_s0,$P/packc_s1" "offset, terminal=$P/packo_s0" \
  --threshold 0.8 --training-at 100,200 --out $P/table.md
