"""File input and output shared by every stage: atomic outputs, bounded reads, owner-named temporaries.

DVC reruns a stage when an output's bytes change, and a crash must never leave
a half-written file where a later stage (or a rerun) would read it, so every
writer in ikpipe goes through :func:`atomic_output`.

Temporary files and staging folders are named after their owner,
``.<name>.ikpipe-<pid>@<host>.<random>``: a process killed before it could clean up
(``kill -9``, a power cut) leaves them behind, and the next writer of the same path
removes those whose process is gone (:func:`remove_stale`) and says so in one line.

ikpipe replaces only what it wrote itself: an existing output must bear the mark of its kind
(:data:`MARKS`, e.g. a dataset's HDF5 attribute ``format``), checked before any work
(:func:`check_replaceable`); ``--force`` (:func:`forced`) waives the mark, never the rule that only a
regular file (or, for a folder output, a folder) is replaced: a device, FIFO or socket never is.

Moving the outputs into place is a command's last step (:mod:`ikpipe.interrupts`: signals are held
during it and ignored after it).
"""

from .bounded import (check_hdf5_attributes, check_npz_members, check_regular_file, load_json_bounded, read_bounded,
                      read_text_bounded)
from .marks import MARKS, check_path_length, check_replaceable, forced
from .outputs import (atomic_output, check_can_create, ensure_writable_dir, file_sha256, lack_of_space, new_hdf5,
                      staged_outputs, write_json_atomic, write_text_atomic)
from .owners import host_name, owned_folder, process_alive

__all__ = ["MARKS", "atomic_output", "check_can_create", "check_hdf5_attributes", "check_npz_members",
           "check_path_length", "check_regular_file", "check_replaceable", "ensure_writable_dir", "file_sha256",
           "forced", "host_name", "lack_of_space", "load_json_bounded", "new_hdf5", "owned_folder", "process_alive",
           "read_bounded", "read_text_bounded", "staged_outputs", "write_json_atomic", "write_text_atomic"]
