# A feeding pipeline with perceptual redundancy (OR-then-AND): either the visual or
# the haptic material estimate suffices, then skill planning and control must both
# be right. Numbers are illustrative.
name: visuo-haptic-feeding
expert_confidence: 1.0
modules:
  - {name: visual_material, parents: [state], gate: AND, confidence: 0.7, query_cost: 0.16}
  - {name: haptic_material, parents: [state], gate: AND, confidence: 0.9, query_cost: 0.16}
  - {name: material, parents: [visual_material, haptic_material], gate: OR, confidence: 1.0, query_cost: 0.16}
  - {name: skill, parents: [material], gate: AND, confidence: 0.4, query_cost: 0.16}
  - {name: trajectory, parents: [skill], gate: AND, confidence: 0.95, query_cost: 0.16}
