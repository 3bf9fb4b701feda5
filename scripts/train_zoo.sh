#!/usr/bin/env bash
# Train (or resume) every option of a domain's zoo in sequence, in the background-friendly way:
#   nohup scripts/train_zoo.sh kinematic lift grasp carry place reach > logs/zoo-kinematic.log 2>&1 &
# Each option resumes its checkpoint in runs/<domain>/<option>-seed0 if one exists, and is
# published to retread/zoo/<domain>/<option>/ when it finishes.
set -uo pipefail
cd "$(dirname "$0")/.."
domain=$1; shift
for option in "$@"; do
  if [ -f "retread/zoo/$domain/$option/manifest.json" ]; then
    echo "$option: already in the zoo, skipped"; continue
  fi
  resume=""
  [ -f "runs/$domain/$option-seed0/checkpoint/state.json" ] && resume="--resume"
  echo "=== $option $(date -u +%FT%TZ) $resume"
  .venv/bin/retread train "$option" --domain "$domain" $resume || echo "$option: FAILED with exit $?"
done
