"""Pure metric functions over arrays (no I/O); `analysis.episode_eval` feeds them from replay."""

from analysis.metrics.affordance import confusion_counts as confusion_counts
from analysis.metrics.affordance import multilabel_scores as multilabel_scores
from analysis.metrics.affordance import tune_thresholds as tune_thresholds
from analysis.metrics.episode import action_smoothness as action_smoothness
from analysis.metrics.episode import first_event_time as first_event_time
from analysis.metrics.latent import bce_sum as bce_sum
from analysis.metrics.latent import kl_per_dim as kl_per_dim
from analysis.metrics.latent import latent_statistics as latent_statistics
from analysis.metrics.segmentation import adjusted_rand_index as adjusted_rand_index
from analysis.metrics.segmentation import hard_assignment as hard_assignment
from analysis.metrics.segmentation import iou_matrix as iou_matrix
from analysis.metrics.segmentation import match_slots as match_slots
from analysis.metrics.segmentation import segmentation_scores as segmentation_scores
from analysis.metrics.segmentation import split_and_merged as split_and_merged
from analysis.metrics.stats import mean_std as mean_std
from analysis.metrics.stats import policy_summary as policy_summary
from analysis.metrics.stats import seed_table as seed_table
from analysis.metrics.stats import t_interval as t_interval
from analysis.metrics.stats import wilson_interval as wilson_interval
