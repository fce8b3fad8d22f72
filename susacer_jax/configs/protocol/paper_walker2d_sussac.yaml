# SusSAC on paper_walker2d: the SAC settings of paper_walker2d_sac.yaml with the sustain schedule of the paper's best SusACER
# run on Walker2D (E_0 2, T_E 100000, as protocol/paper_walker2d_susacer.yaml) and SusACER's hold limit n = 4.
defaults:
  - paper_walker2d_sac
  - _self_
e0: 2
te: 100000
hold_limit: 4
