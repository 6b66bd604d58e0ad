# Table 3, no stage-1 QA: the infrastructure model is not trained in stage 1 (its fresh backbone
# goes to stage 3; its advice is not expected to parse).
base: full.yaml
variant: {qa_level: none}
