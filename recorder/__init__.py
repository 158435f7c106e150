"""rolldeck's episode format: typed records, protobuf schemas, the MCAP writer, run folders.

The recorder imports none of rolldeck's other packages. Layout and conventions:
`recorder/SCHEMA.md`.
"""

from recorder.errors import RecorderError as RecorderError
from recorder.mcap_sink import EpisodeWriter as EpisodeWriter
from recorder.records import AFFORDANCES as AFFORDANCES
from recorder.records import AffordancePrediction as AffordancePrediction
from recorder.records import BodyPoses as BodyPoses
from recorder.records import CameraFrame as CameraFrame
from recorder.records import CameraInfo as CameraInfo
from recorder.records import EpisodeInfo as EpisodeInfo
from recorder.records import EpisodeSummary as EpisodeSummary
from recorder.records import Latent as Latent
from recorder.records import ModelSource as ModelSource
from recorder.records import ObjectInfo as ObjectInfo
from recorder.records import SceneBundle as SceneBundle
from recorder.records import SlotSet as SlotSet
from recorder.records import Step as Step
from recorder.run import RunWriter as RunWriter
from recorder.schema import SCHEMA_VERSION as SCHEMA_VERSION
from recorder.sink import Sink as Sink
from recorder.topics import TopicKind as TopicKind
