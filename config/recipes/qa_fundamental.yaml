# Table 3, fundamental QA only: stage 1 trains on scene_description, traffic_rules, presence
# and counting; no ego-personalised types (ego_grounding, in_view_masking, counterfactual,
# recommendation), so the advice format is never seen.
base: full.yaml
variant: {qa_level: fundamental}
