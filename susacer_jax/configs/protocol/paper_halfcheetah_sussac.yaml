# SusSAC on paper_halfcheetah: the SAC settings of paper_halfcheetah_sac.yaml with the sustain schedule of the paper's best SusACER
# run on HalfCheetah (E_0 4, T_E 300000, as protocol/paper_halfcheetah_susacer.yaml) and SusACER's hold limit n = 4.
defaults:
  - paper_halfcheetah_sac
  - _self_
e0: 4
te: 300000
hold_limit: 4
