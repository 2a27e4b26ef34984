#!/usr/bin/env bash
# Re-record the committed golden bag (bags/golden_paper2x2): the paper's 2x2
# MVM experiment (config/paper_mvm.yaml) through the graph, recorded by the
# orchestrator. Run from the repository root: bash scripts/record_golden_bag.sh
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
bash scripts/setup.sh
source scripts/env.sh
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
python - "$work" <<'PY'
import sys
from pathlib import Path
import yaml
work = Path(sys.argv[1])
config = yaml.safe_load(Path('ros2_ws/src/photonic_cli/config/paper_mvm.yaml').read_text())
config['orchestrator']['parameters'].update(bag_dir=str(work / 'bags'), run_name='golden')
(work / 'golden.yaml').write_text(yaml.safe_dump(config, sort_keys=False))
PY
photonic mvm "$work/golden.yaml" --report "$work/report.json"
recorded=("$work"/bags/*)
rm -rf bags/golden_paper2x2
mkdir -p bags/golden_paper2x2
# The bag's files keep their recorded name inside metadata.yaml: copy as they are,
# with the run's report (what the replay test recomputes from the raw readings).
cp "${recorded[0]}"/* bags/golden_paper2x2/
cp "$work/report.json" bags/golden_paper2x2/report.json
photonic bag info bags/golden_paper2x2
