"""phasesync: phase-based analysis and design of synchronizing controllers.

Implements Mao, Wang, Chen, Qiu, *Diversity and Interaction Quality of a Heterogeneous
Multi-Agent System Applied to a Synchronization Problem*.
"""

from . import errors as errors
from .agents import Agent as Agent
from .agents import PersistentPart as PersistentPart
from .alignment import AlignmentProblem as AlignmentProblem
from .alignment import AlignmentResult as AlignmentResult
from .alignment import Diversity as Diversity
from .alignment import align as align
from .alignment import diversity as diversity
from .alignment import robust_align as robust_align
from .analysis import GraphAnalysis as GraphAnalysis
from .analysis import analyze_graph as analyze_graph
from .conditions import Conditions as Conditions
from .conditions import evaluate_conditions as evaluate_conditions
from .controllers import FIRController as FIRController
from .controllers import StateSpaceController as StateSpaceController
from .design import Design as Design
from .design import design as design
from .design import interpolate_fir as interpolate_fir
from .essential import EssentialPhase as EssentialPhase
from .essential import essential_phase as essential_phase
from .essential import essential_phase_bound as essential_phase_bound
from .essential import essential_phase_exact as essential_phase_exact
from .essential import essential_phase_root as essential_phase_root
from .examples import paper_network as paper_network
from .graph import FrobeniusForm as FrobeniusForm
from .graph import decompose as decompose
from .graph import laplacian_matrix as laplacian_matrix
from .graph import validate_laplacian as validate_laplacian
from .network import Network as Network
from .nonlinear import StableNonlinearity as StableNonlinearity
from .nonlinear import make_nonlinearity as make_nonlinearity
from .nonlinear import register_nonlinearity as register_nonlinearity
from .phase import MatrixClass as MatrixClass
from .phase import classify as classify
from .phase import max_abs_phase as max_abs_phase
from .phase import numerical_range as numerical_range
from .phase import phase_interval as phase_interval
from .phase import phase_lmi_holds as phase_lmi_holds
from .phase import phases as phases
from .simulate import SimulationResult as SimulationResult
from .simulate import simulate as simulate
from .spec import dump_network as dump_network
from .spec import load_network as load_network

__version__ = "0.1.0"
