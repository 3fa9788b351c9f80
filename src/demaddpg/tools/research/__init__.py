"""The research probes: why learned guards do or do not protect.

- `diagnose`: a trained run's critics against Monte-Carlo returns, whether the team critic ranks
  blocking above standing still, action-gradient sizes, and how controllable the threat is
  (`demaddpg diagnose`, diagnosis.json);
- `probe`: whether a network of the global critic's shape can regress the blocked threat from
  labelled states at all (`demaddpg probe`).
"""
