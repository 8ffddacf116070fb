"""The public names of :mod:`phasesync`, for type checkers and for the lazy loader.

``__init__.py`` reads this list (``lazy_loader.attach_stub``): a name is imported when it is
first used, so that ``import phasesync`` and the CLI start without loading numpy, scipy or
CVXPY until a command needs them.
"""

from . import errors as errors
from ._agents import Agent as Agent
from ._agents import PersistentPart as PersistentPart
from ._alignment import AlignmentProblem as AlignmentProblem
from ._alignment import AlignmentResult as AlignmentResult
from ._alignment import Diversity as Diversity
from ._alignment import align as align
from ._alignment import diversity as diversity
from ._alignment import robust_align as robust_align
from ._analysis import GraphAnalysis as GraphAnalysis
from ._analysis import analyze_graph as analyze_graph
from ._clustering import ClusterCheck as ClusterCheck
from ._clustering import Clustering as Clustering
from ._clustering import check_clusters as check_clusters
from ._clustering import cluster_agents as cluster_agents
from ._clustering import plot_clusters as plot_clusters
from ._conditions import Conditions as Conditions
from ._conditions import evaluate_conditions as evaluate_conditions
from ._controllers import FIRController as FIRController
from ._controllers import StateSpaceController as StateSpaceController
from ._design import Design as Design
from ._design import design as design
from ._design import interpolate_fir as interpolate_fir
from ._essential import EssentialPhase as EssentialPhase
from ._essential import essential_phase as essential_phase
from ._essential import essential_phase_bound as essential_phase_bound
from ._essential import essential_phase_exact as essential_phase_exact
from ._essential import essential_phase_root as essential_phase_root
from ._examples import paper_network as paper_network
from ._generate import planted_family_network as planted_family_network
from ._generate import planted_phase_set as planted_phase_set
from ._generate import random_agents as random_agents
from ._generate import random_graph as random_graph
from ._generate import random_network as random_network
from ._graph import FrobeniusForm as FrobeniusForm
from ._graph import decompose as decompose
from ._graph import laplacian_matrix as laplacian_matrix
from ._graph import validate_laplacian as validate_laplacian
from ._interop import closed_loop as closed_loop
from ._interop import controllers_to_control as controllers_to_control
from ._network import Network as Network
from ._nonlinear import StableNonlinearity as StableNonlinearity
from ._nonlinear import make_nonlinearity as make_nonlinearity
from ._nonlinear import register_nonlinearity as register_nonlinearity
from ._outcome import Outcome as Outcome
from ._phase import MatrixClass as MatrixClass
from ._phase import classify as classify
from ._phase import congruence_balance as congruence_balance
from ._phase import max_abs_phase as max_abs_phase
from ._phase import numerical_range as numerical_range
from ._phase import phase_interval as phase_interval
from ._phase import phase_lmi_holds as phase_lmi_holds
from ._phase import phases as phases
from ._report import write_outputs as write_outputs
from ._simulate import SimulationResult as SimulationResult
from ._simulate import simulate as simulate
from ._spec import dump_network as dump_network
from ._spec import dumps_network as dumps_network
from ._spec import load_network as load_network
from ._spec import loads_network as loads_network
from ._spec import network_from_dict as network_from_dict

__version__: str
