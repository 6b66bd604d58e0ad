# Table 5, communication ratio 1:1: the roadside model runs on every sweep (stage 3 trains on
# that schedule; evaluate_planning follows the ego folder's ratio unless --ratio is given).
base: full.yaml
stage3: {ratio: 1}
