"""rolldeck's statistics layer: every verdict (report, compare, regress, studies) comes from it.

Declare the design (`Design`: random levels outermost first, the unit, what pairs two
arms), hold the data as a tidy table (`Observations`), then:

- `estimate_mean`: a metric's mean with a 95% interval clustered at the top level
  (cluster-robust t by default, the cluster bootstrap or GEE on request; `bounds` keep a
  rate or a bounded reward inside its range);
- `paired_difference` / `unpaired_difference` / `difference`: two arms compared, the pairing
  kept inside the clustering, with a cluster sign-flip or permutation p beside the t p;
- `Family`: a table's tests with Holm or Benjamini–Hochberg, adjusted intervals and the
  "resolved" flag (adjusted p < alpha and the adjusted interval excludes 0);
- `Hypothesis` / `judge`: pre-registered hypotheses confirmed, refuted (TOST or the wrong
  side), indeterminate (with the minimum detectable effect) or exploratory;
- `config_identity` / `config_difference`: like with like, runs grouped by config minus seeds
  (report and compare use them; `SEED_KEYS` names what a repeat may change).

Pure numpy and scipy; statsmodels is imported only by `estimate_mean(method="gee")`.
Deterministic given a seed. Results are small frozen dataclasses with `to_json()`.
"""

from analysis.stats.design import LEVELS as LEVELS
from analysis.stats.design import Design as Design
from analysis.stats.design import Observations as Observations
from analysis.stats.design import Units as Units
from analysis.stats.design import to_units as to_units
from analysis.stats.differences import difference as difference
from analysis.stats.differences import paired_difference as paired_difference
from analysis.stats.differences import permutation_p as permutation_p
from analysis.stats.differences import sign_flip_p as sign_flip_p
from analysis.stats.differences import unpaired_difference as unpaired_difference
from analysis.stats.errors import StatsError as StatsError
from analysis.stats.estimate import estimate_mean as estimate_mean
from analysis.stats.family import CORRECTIONS as CORRECTIONS
from analysis.stats.family import AdjustedTest as AdjustedTest
from analysis.stats.family import Family as Family
from analysis.stats.family import FamilyResult as FamilyResult
from analysis.stats.family import adjust_p as adjust_p
from analysis.stats.family import interval_at as interval_at
from analysis.stats.hypotheses import DIRECTIONS as DIRECTIONS
from analysis.stats.hypotheses import VERDICTS as VERDICTS
from analysis.stats.hypotheses import Hypothesis as Hypothesis
from analysis.stats.hypotheses import Verdict as Verdict
from analysis.stats.hypotheses import judge as judge
from analysis.stats.identity import SEED_KEYS as SEED_KEYS
from analysis.stats.identity import config_difference as config_difference
from analysis.stats.identity import config_identity as config_identity
from analysis.stats.results import METHODS as METHODS
from analysis.stats.results import Difference as Difference
from analysis.stats.results import Estimate as Estimate
