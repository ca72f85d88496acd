# fault_monitor: `make demo` runs the main job, `make test` runs every test.
# Both create .venv (Python 3.11) from requirements.txt on first use and set the ROS
# environment themselves: no sourcing, no other step.
SHELL := /bin/bash
.SHELLFLAGS := -eu -o pipefail -c
PYTHON ?= python3.11
VENV := .venv
BIN := $(CURDIR)/$(VENV)/bin
STAMP := $(VENV)/.installed
DURATION ?= 60

# ROS 2 from PyPI wheels installs into the venv prefix.
export AMENT_PREFIX_PATH := $(CURDIR)/$(VENV)
export RMW_IMPLEMENTATION ?= rmw_fastrtps_cpp
# DDS stays on this machine, in a domain claimed for this make run (see fault_monitor/ros/env.py).
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
export ROS_DOMAIN_ID := $(shell exec $(PYTHON) -m fault_monitor.ros.env)
export ROS_LOG_DIR ?= $(CURDIR)/.ros_log
export PYTHONUNBUFFERED := 1
export PATH := $(BIN):$(PATH)

.PHONY: venv test demo bench compare model evaluate validation ensemble ensemble-1600 torque-lead torque-lead-benches data-scale ema-lead bags dataset clean

$(STAMP): requirements.txt setup.py setup.cfg package.xml
	@echo "== creating $(VENV) (first use only)"
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --disable-pip-version-check -r requirements.txt
	$(BIN)/pip install --quiet --disable-pip-version-check --no-deps --no-build-isolation -e .
	@touch $@

venv: $(STAMP)

# The test files run in PYTEST_WORKERS processes (pytest-xdist, each file in one of them so that its
# module fixtures are built once; every test claims its own ROS domain and binds port 0): 2 where the
# machine has 2 cores or more, since a serial run leaves one of 2 cores idle (101 % CPU: the live
# tests wait on real time). PYTEST_WORKERS=0 runs them in one process.
PYTEST_WORKERS ?= $(shell [ "$$(nproc)" -ge 2 ] && echo 2 || echo 0)
test: $(STAMP)
	$(BIN)/python -m pytest -q -ra $(if $(filter-out 0,$(PYTEST_WORKERS)),-n $(PYTEST_WORKERS) --dist loadfile) \
		$(PYTEST_ARGS)

demo: $(STAMP)
	$(BIN)/demo --duration $(DURATION)

# The training data of the shipped model (git-ignored; minutes on 2 cores).
GENERALIZATION := data/generalization/dataset.json
$(GENERALIZATION): | $(STAMP)
	$(BIN)/generate_dataset --protocol generalization --episodes 800 --seed 1 --mismatch 0.1 --out data/generalization

# Unseen episodes (a seed never used in training, no mismatch): the README's evaluation.
UNSEEN := data/unseen/dataset.json
$(UNSEEN): | $(STAMP)
	$(BIN)/generate_dataset --protocol generalization --episodes 100 --seed 20261215 --out data/unseen

# Validation episodes for the operating point (a third seed, no mismatch): where the shipped
# class-wise powers were confirmed against the runner-up and F8's was chosen (README, "The operating point":
# the two grids, results/operating_point_search_*), and the offset rule-out's wait after a restart
# (README, "An offset ruled out too early": the settle grid).
VALIDATION := data/validation/dataset.json
$(VALIDATION): | $(STAMP)
	$(BIN)/generate_dataset --protocol generalization --episodes 100 --seed 20261223 --out data/validation
validation: $(STAMP) $(VALIDATION)
	$(BIN)/evaluate --data data/validation --split all --hop 64 --out results/validation_20261223/shipped
	$(BIN)/python bench/operating_point_search.py --data data/validation --vary F8=0.25,0.5,0.75 F9=0.25,0.5,0.75 \
		--tag f8_f9_validation
	$(BIN)/python bench/operating_point_search.py --data data/validation --vary F6=0.25,0.5,0.75 F8=0.25,0.5 \
		--tag f6_f8_validation
	$(BIN)/python bench/operating_point_search.py --data data/validation --settle 0,1,2,3,4,6 --tag settle_validation

# Benchmarks quoted in README.md (each prints its figures and writes results/).
bench: $(STAMP) $(GENERALIZATION)
	$(BIN)/python bench/bench_sim.py
	$(BIN)/python bench/bench_monitor.py
	$(BIN)/python bench/bench_replay.py
	$(BIN)/python bench/bench_dashboards.py
	$(BIN)/python bench/bench_train.py
	$(BIN)/python bench/bench_mismatch.py
	$(BIN)/python bench/bench_inference.py

# The classifier comparison and the N1 sweep (results/compare_*.md, seeds_dcnn.md, window_sweep*.md,
# offset_evidence.md).
# Hours on 2 cores; resumable (finished runs are cached under data/bench_cache/). Its generalization
# data: the first 300 of the shipped model's 800 episodes (same seed, mismatch and split rule).
COMPARE_GENERALIZATION := data/generalization_300
$(COMPARE_GENERALIZATION)/dataset.json: | $(STAMP)
	$(BIN)/generate_dataset --protocol generalization --episodes 800 --limit 300 --seed 1 --mismatch 0.1 \
		--out $(COMPARE_GENERALIZATION)
compare: $(STAMP) $(COMPARE_GENERALIZATION)/dataset.json
	test -f data/paper/dataset.json || $(BIN)/generate_dataset --protocol paper --seed 1 --out data/paper
	$(BIN)/python bench/compare_methods.py --stage all --generalization-data $(COMPARE_GENERALIZATION) \
		--seed-protocols paper generalization
	$(BIN)/python bench/sweep_window.py --data $(COMPARE_GENERALIZATION)
	$(BIN)/python bench/sweep_window.py --data $(COMPARE_GENERALIZATION) --variant d --windows 512
	$(BIN)/python bench/offset_evidence.py --generalization-data $(COMPARE_GENERALIZATION)

# Reproduce the shipped model (models/dcnn.pt, models/dcnn.json, models/dcnn_training.png): the recipe, then
# its class-wise powers (README, "The operating point"). The sensor fit's restart at an onset step
# (--restart-jump-deg 0.1) is in the recipe since 2026-12-24; the leads built from MODEL_ARGS before
# that (seed%, the torque and data-scale leads) were measured without it (README says which).
MODEL_ARGS := --window 512 --epochs 30 --max-per-class 2000 --patience 8 --seed 0 --restart-jump-deg 0.1
# The shipped powers: 0.25 for every class with a sensor fault (F8's chosen on validation episodes, 2026-12-25,
# bench/operating_point_search.py). The leads below were measured at the powers shipped before it (F8 at 0.75),
# LEAD_CLASS_ALPHA, so that their targets reproduce their README figures.
CLASS_ALPHA := F1=0.25 F2=0.25 F3=0.25 F4=0.75 F5=0.25 F6=0.75 F7=0.75 F8=0.25 F9=0.25 F10=0.75
LEAD_CLASS_ALPHA := $(CLASS_ALPHA) F8=0.75
model: $(STAMP) $(GENERALIZATION)
	$(BIN)/train --data data/generalization --out models/dcnn.pt $(MODEL_ARGS)
	$(BIN)/python tools/set_operating_point.py --model models/dcnn.pt --class-alpha $(CLASS_ALPHA)

# The ensemble lead (README, "An ensemble of the shipped recipe's seeds"): the shipped model's recipe at
# seeds 1 and 2, joined with the shipped model, each member and the ensemble scored on the same windows.
ENSEMBLE_MEMBERS := data/exp/seed1.pt data/exp/seed2.pt
data/exp/seed%.pt: | $(STAMP) $(GENERALIZATION)
	$(BIN)/train --data data/generalization --out $@ $(filter-out --seed 0,$(MODEL_ARGS)) --seed $*
ensemble: $(STAMP) $(UNSEEN) $(VALIDATION) $(ENSEMBLE_MEMBERS)
	$(BIN)/python tools/ensemble_models.py --members models/dcnn.pt $(ENSEMBLE_MEMBERS) --out data/exp/ens3.pt
	$(BIN)/python bench/bench_ensemble.py --members models/dcnn.pt $(ENSEMBLE_MEMBERS) --data data/unseen data/validation
	$(BIN)/evaluate --model data/exp/ens3.pt --data data/unseen --split all --hop 64 --out results/ensemble_lead/ens3_unseen
	$(BIN)/evaluate --model data/exp/ens3.pt --data data/validation --split all --hop 64 \
		--out results/ensemble_lead/ens3_validation
	$(BIN)/python bench/bench_monitor.py --skip-live --model data/exp/ens3.pt --tag ensemble3

# The weights' moving-average lead (README, "The shipped recipe with the weights' average"): make model's
# recipe with --ema-decay 0.995, F6's power chosen on validation (0.5), scored as the shipped model is.
EMA_LEAD := data/exp/ema/dcnn.pt
EMA_CLASS_ALPHA := $(CLASS_ALPHA) F6=0.5
$(EMA_LEAD): | $(STAMP) $(GENERALIZATION)
	$(BIN)/train --data data/generalization --out $@ $(MODEL_ARGS) --ema-decay 0.995
ema-lead: $(STAMP) $(EMA_LEAD) $(UNSEEN) $(VALIDATION)
	$(BIN)/python tools/set_operating_point.py --model $(EMA_LEAD) --class-alpha $(EMA_CLASS_ALPHA)
	$(BIN)/evaluate --model $(EMA_LEAD) --data data/validation --split all --hop 64 --out results/validation_20261223/ema
	$(BIN)/python bench/operating_point_search.py --model $(EMA_LEAD) --data data/validation \
		--vary F6=0.25,0.5,0.75 F8=0.25,0.5 --tag ema_f6_f8_validation
	$(BIN)/evaluate --model $(EMA_LEAD) --data data/unseen --split all --hop 64 --out results/ema/eval_unseen
	$(BIN)/evaluate --model $(EMA_LEAD) --data data/unseen --split all --hop 64 --no-commands \
		--out results/ema/eval_unseen_no_commands
	$(BIN)/python bench/bench_monitor.py --skip-live --model $(EMA_LEAD) --tag ema
	$(BIN)/python tools/bag_expectations.py --model $(EMA_LEAD) --out results/ema/bags_expected.json
	$(BIN)/python bench/bench_no_commands.py --model $(EMA_LEAD) --tag ema
	$(BIN)/python bench/bench_mismatch.py --model $(EMA_LEAD) --tag ema

# The torque-pairing lead (README, "Timing: which torque drove which motion"): the shipped recipe on the
# same 800 episodes identified and paired with torque_lead 1, scored on the same unseen and validation
# episodes (their calibrations identified the same way) at the shipped class-wise powers, and online.
# Then F8 at 0.25, chosen on bench_monitor's onsets and confirmed on validation. About 90 min on 2 cores
# (the 1 000 episodes' commissioning runs are most of it).
LEAD1 := data/lead1
$(LEAD1)/generalization/dataset.json: | $(STAMP)
	$(BIN)/generate_dataset --protocol generalization --episodes 800 --seed 1 --mismatch 0.1 --torque-lead 1 \
		--out $(LEAD1)/generalization
$(LEAD1)/unseen/dataset.json: | $(STAMP)
	$(BIN)/generate_dataset --protocol generalization --episodes 100 --seed 20261215 --torque-lead 1 --out $(LEAD1)/unseen
$(LEAD1)/validation/dataset.json: | $(STAMP)
	$(BIN)/generate_dataset --protocol generalization --episodes 100 --seed 20261223 --torque-lead 1 \
		--out $(LEAD1)/validation
data/exp/lead1c.pt: | $(STAMP) $(LEAD1)/generalization/dataset.json
	$(BIN)/train --data $(LEAD1)/generalization --out $@ $(MODEL_ARGS)
torque-lead: $(STAMP) data/exp/lead1c.pt $(LEAD1)/unseen/dataset.json $(LEAD1)/validation/dataset.json
	cp data/exp/lead1c.pt data/exp/lead1c_cw.pt && cp data/exp/lead1c.json data/exp/lead1c_cw.json
	$(BIN)/python tools/set_operating_point.py --model data/exp/lead1c_cw.pt --class-alpha $(LEAD_CLASS_ALPHA)
	$(BIN)/evaluate --model data/exp/lead1c_cw.pt --data $(LEAD1)/unseen --split all --hop 64 \
		--out results/torque_lead/lead1_classwise_unseen
	$(BIN)/evaluate --model data/exp/lead1c_cw.pt --data $(LEAD1)/validation --split all --hop 64 \
		--out results/torque_lead/lead1_classwise_validation
	$(BIN)/python bench/bench_monitor.py --skip-live --model data/exp/lead1c_cw.pt --tag torque_lead1
	cp data/exp/lead1c.pt data/exp/lead1c_f8.pt && cp data/exp/lead1c.json data/exp/lead1c_f8.json
	$(BIN)/python tools/set_operating_point.py --model data/exp/lead1c_f8.pt \
		--class-alpha F1=0.25 F2=0.25 F3=0.25 F4=0.75 F5=0.25 F6=0.75 F7=0.75 F8=0.25 F9=0.25 F10=0.75
	$(BIN)/python bench/bench_monitor.py --skip-live --model data/exp/lead1c_f8.pt --tag torque_lead1_f8_025
	$(BIN)/evaluate --model data/exp/lead1c_f8.pt --data $(LEAD1)/validation --split all --hop 64 \
		--out results/torque_lead/lead1_f8_025_validation
	$(BIN)/evaluate --model data/exp/lead1c_f8.pt --data $(LEAD1)/unseen --split all --hop 64 \
		--out results/torque_lead/lead1_f8_025_unseen
	$(MAKE) torque-lead-benches

# Every shipped-model bench on the F8-at-0.25 variant (README, "Timing: which torque drove which motion"),
# tagged so that the shipped model's figures stay; about 50 min (bench_mismatch is most of it).
LEAD1_MODEL := data/exp/lead1c_f8.pt
torque-lead-benches: $(STAMP) $(LEAD1)/unseen/dataset.json $(LEAD1)/generalization/dataset.json $(GENERALIZATION)
	$(BIN)/evaluate --model $(LEAD1_MODEL) --data $(LEAD1)/unseen --split all --hop 64 --no-commands \
		--out results/torque_lead/lead1_f8_025_unseen_no_commands
	$(BIN)/evaluate --model $(LEAD1_MODEL) --data $(LEAD1)/generalization --split test --hop 64 \
		--out results/torque_lead/lead1_f8_025_test_split
	$(BIN)/evaluate --data data/generalization --split test --hop 64 --out results/torque_lead/lead0_test_split
	$(BIN)/python bench/offset_episodes.py --data $(LEAD1)/unseen --models $(LEAD1_MODEL) --alphas 0 0.75 \
		--classes F2 F6 F8 --tag torque_lead1_f8_025
	$(BIN)/python bench/bench_no_commands.py --model $(LEAD1_MODEL) --tag torque_lead1_f8_025
	$(BIN)/python tools/bag_expectations.py --model $(LEAD1_MODEL) --out results/torque_lead/bags_expected_lead1_f8_025.json
	$(BIN)/python bench/bench_mismatch.py --model $(LEAD1_MODEL) --tag torque_lead1_f8_025

# The data-scale lead (README, "Twice the episodes"): the shipped recipe on 1 600 episodes of a seed of their own
# (25 min to generate on 2 cores, 7 min to train), scored on the same unseen and validation episodes at the
# shipped class-wise powers, then with F8 at 0.25 and 0.5 (the trade against F6) and F2 at 0.5 and 0.75 (the
# healthy arm's F2 claims), the online bench on the class-wise and the F2 0.5 copies, and the mismatch and
# no-command benches on the F2 0.5 copy, tagged. About 1 h 15 min in all.
SCALE := data/generalization_1600
$(SCALE)/dataset.json: | $(STAMP)
	$(BIN)/generate_dataset --protocol generalization --episodes 1600 --seed 2 --mismatch 0.1 --out $(SCALE)
data/exp/d1600.pt: | $(STAMP) $(SCALE)/dataset.json
	$(BIN)/train --data $(SCALE) --out $@ $(MODEL_ARGS)
data-scale: $(STAMP) data/exp/d1600.pt $(UNSEEN) $(VALIDATION)
	for variant in cw: f8_0.25:F8=0.25 f8_0.5:F8=0.5 f2_0.5:F2=0.5 f2_0.75:F2=0.75; do \
		name=$${variant%%:*}; change=$${variant#*:}; copy=data/exp/d1600_$$name.pt; \
		cp data/exp/d1600.pt $$copy && cp data/exp/d1600.json $${copy%.pt}.json && \
		$(BIN)/python tools/set_operating_point.py --model $$copy --class-alpha $(LEAD_CLASS_ALPHA) $$change && \
		for set in unseen validation; do $(BIN)/evaluate --model $$copy --data data/$$set --split all --hop 64 \
			--out results/data_scale/d1600_$${name}_$$set || exit 1; done || exit 1; \
	done
	$(BIN)/python bench/bench_monitor.py --skip-live --model data/exp/d1600_cw.pt --tag data1600
	$(BIN)/python bench/bench_monitor.py --skip-live --model data/exp/d1600_f2_0.5.pt --tag data1600_f2_05
	$(BIN)/python bench/bench_mismatch.py --model data/exp/d1600_f2_0.5.pt --tag data1600_f2_05
	$(BIN)/python bench/bench_no_commands.py --model data/exp/d1600_f2_0.5.pt --tag data1600_f2_05

# The seeded ensemble lead (README, "Three seeds of the 1 600 episodes"): the data-scale recipe at seeds 0, 1 and 2
# (seed 0: data-scale's network), joined, given the shipped class-wise powers, scored on the same unseen and
# validation episodes beside each member (bench_ensemble; seed 0's class-wise copy first, whose powers every row
# uses) and online; then F8 at 0.5 and 0.25 on validation, the 0.25 copy online (chosen there), on the unseen
# episodes and in the mismatch and no-command benches. About 1 h 20 min once data-scale's network exists
# (8-12 min per member; bench_mismatch is 40 min of it).
SEEDS1600 := data/exp/seeds1600
$(SEEDS1600)/d1600_s%.pt: | $(STAMP) $(SCALE)/dataset.json
	$(BIN)/train --data $(SCALE) --out $@ $(filter-out --seed 0,$(MODEL_ARGS)) --seed $*
# Seed 0 is data-scale's network, copied: the model id hashes the file torch.save wrote, which names its stem.
$(SEEDS1600)/d1600_s0.pt: | data/exp/d1600.pt
	mkdir -p $(SEEDS1600) && cp data/exp/d1600.pt $@ && cp data/exp/d1600.json $(@:.pt=.json)
$(SEEDS1600)/ens3.pt: $(SEEDS1600)/d1600_s0.pt $(SEEDS1600)/d1600_s1.pt $(SEEDS1600)/d1600_s2.pt
	$(BIN)/python tools/ensemble_models.py --members $^ --out $@
	$(BIN)/python tools/set_operating_point.py --model $@ --class-alpha $(LEAD_CLASS_ALPHA)
ensemble-1600: $(STAMP) $(SEEDS1600)/ens3.pt $(UNSEEN) $(VALIDATION)
	cp $(SEEDS1600)/d1600_s0.pt $(SEEDS1600)/d1600_s0_cw.pt && cp $(SEEDS1600)/d1600_s0.json $(SEEDS1600)/d1600_s0_cw.json
	$(BIN)/python tools/set_operating_point.py --model $(SEEDS1600)/d1600_s0_cw.pt --class-alpha $(LEAD_CLASS_ALPHA)
	$(BIN)/python bench/bench_ensemble.py --members $(SEEDS1600)/d1600_s0_cw.pt $(SEEDS1600)/d1600_s1.pt \
		$(SEEDS1600)/d1600_s2.pt --data data/unseen data/validation --tag seeds1600
	for set in unseen validation; do $(BIN)/evaluate --model $(SEEDS1600)/ens3.pt --data data/$$set --split all \
		--hop 64 --out results/ensemble_1600/ens3_$$set || exit 1; done
	$(BIN)/python bench/bench_monitor.py --skip-live --model $(SEEDS1600)/ens3.pt --tag ensemble1600
	for f8 in 0.5 0.25; do copy=$(SEEDS1600)/ens3_f8_$$f8.pt; \
		cp $(SEEDS1600)/ens3.pt $$copy && cp $(SEEDS1600)/ens3.json $${copy%.pt}.json && \
		$(BIN)/python tools/set_operating_point.py --model $$copy --class-alpha $(LEAD_CLASS_ALPHA) F8=$$f8 && \
		$(BIN)/evaluate --model $$copy --data data/validation --split all --hop 64 \
			--out results/ensemble_1600/ens3_f8_$${f8}_validation || exit 1; \
	done
	$(BIN)/python bench/bench_monitor.py --skip-live --model $(SEEDS1600)/ens3_f8_0.25.pt --tag ensemble1600_f8_025
	$(BIN)/evaluate --model $(SEEDS1600)/ens3_f8_0.25.pt --data data/unseen --split all --hop 64 \
		--out results/ensemble_1600/ens3_f8_0.25_unseen
	$(BIN)/python bench/bench_mismatch.py --model $(SEEDS1600)/ens3_f8_0.25.pt --tag ensemble1600_f8_025
	$(BIN)/python bench/bench_no_commands.py --model $(SEEDS1600)/ens3_f8_0.25.pt --tag ensemble1600_f8_025

# Score the shipped model on the unseen episodes (results/eval_unseen/, the README's table).
evaluate: $(STAMP) $(UNSEEN)
	$(BIN)/evaluate --data data/unseen --split all --hop 64 --out results/eval_unseen
	$(BIN)/evaluate --data data/unseen --split all --hop 64 --no-commands --out results/eval_unseen_no_commands

# Reproduce the shipped scenario bags (bags/*.mcap).
bags: $(STAMP)
	$(BIN)/generate_bags --out bags

clean:
	rm -rf $(VENV) build install log .pytest_cache .ros_log
