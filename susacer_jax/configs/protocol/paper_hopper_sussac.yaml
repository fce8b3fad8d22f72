# SusSAC on paper_hopper: the SAC settings of paper_hopper_sac.yaml with the sustain schedule of the paper's best SusACER
# run on Hopper (E_0 2, T_E 300000, as protocol/paper_hopper_susacer.yaml) and SusACER's hold limit n = 4.
defaults:
  - paper_hopper_sac
  - _self_
e0: 2
te: 300000
hold_limit: 4
