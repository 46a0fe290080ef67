# @package _global_
# Table 3, TOSCA_r: pairs within each category (cat0-cat1, david0-david5, ...). Paper: 1.2.
defaults:
  - override /data: tosca_r
