"""phasesync: phase-based analysis and design of synchronizing controllers.

Implements Mao, Wang, Chen, Qiu, *Diversity and Interaction Quality of a Heterogeneous
Multi-Agent System Applied to a Synchronization Problem*.
"""

from . import errors as errors
from .alignment import AlignmentProblem as AlignmentProblem
from .alignment import AlignmentResult as AlignmentResult
from .alignment import Diversity as Diversity
from .alignment import align as align
from .alignment import diversity as diversity
from .alignment import robust_align as robust_align
from .analysis import GraphAnalysis as GraphAnalysis
from .analysis import analyze_graph as analyze_graph
from .essential import EssentialPhase as EssentialPhase
from .essential import essential_phase as essential_phase
from .essential import essential_phase_bound as essential_phase_bound
from .essential import essential_phase_exact as essential_phase_exact
from .essential import essential_phase_root as essential_phase_root
from .graph import FrobeniusForm as FrobeniusForm
from .graph import decompose as decompose
from .graph import laplacian_matrix as laplacian_matrix
from .graph import validate_laplacian as validate_laplacian
from .phase import MatrixClass as MatrixClass
from .phase import classify as classify
from .phase import max_abs_phase as max_abs_phase
from .phase import numerical_range as numerical_range
from .phase import phase_interval as phase_interval
from .phase import phase_lmi_holds as phase_lmi_holds
from .phase import phases as phases

__version__ = "0.1.0"
