/* comm.h — the process group of a data-parallel e3g-train run: a thin wrapper over MPI (built
 * when meson finds it), or, without MPI, the same calls for one process. Process-global (MPI is):
 * no handle. Collectives are called by every rank in the same order with matching sizes; a rank
 * that fails calls e3g_comm_abort so the others do not wait for it forever.
 *
 * Not here: what is gathered and how it is combined (fit.c, train/nn's graph gather); this file
 * only moves bytes, in rank order. */
#ifndef E3G_TRAIN_COMM_H
#define E3G_TRAIN_COMM_H

#include <stddef.h>
#include <stdint.h>

/* Starts MPI when built with it and started by mpirun (its environment says so); a plain start
 * is one rank without MPI. Call once, first thing in main. */
void e3g_comm_init(int *argc, char ***argv);
/* Ends MPI (after a barrier); a no-op without it or when init was not called. */
void e3g_comm_finalize(void);
/* Ends every rank with status code (MPI_Abort); without MPI: exit(code). */
void e3g_comm_abort(int code);
int e3g_comm_rank(void);
int e3g_comm_size(void);
/* 1 when this build has MPI (the process may still be alone). */
int e3g_comm_have_mpi(void);
void e3g_comm_barrier(void);
/* Rank r contributes counts[r] values (in: counts[rank] values); out receives every rank's values
 * concatenated in rank order (sum of counts). counts is the same array on every rank. */
void e3g_comm_allgather_f64(const double *in, const int *counts, double *out);
void e3g_comm_allgather_f32(const float *in, const int *counts, float *out);
/* bytes from root's buf to everyone's buf. */
void e3g_comm_bcast(void *buf, size_t bytes, int root);

#endif
