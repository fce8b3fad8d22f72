# SusSAC on paper_ant: the SAC settings of paper_ant_sac.yaml with the sustain schedule of the paper's best SusACER
# run on Ant (E_0 4, T_E 30000, as protocol/paper_ant_susacer.yaml) and SusACER's hold limit n = 4.
defaults:
  - paper_ant_sac
  - _self_
e0: 4
te: 30000
hold_limit: 4
