/* comm.c — the process group (comm.h): MPI calls when E3G_HAVE_MPI is defined (meson found an
 * MPI) and a launcher started the process, otherwise the one-process equivalents (a gather is a
 * copy, a broadcast nothing). Not here: any decision about which rank does what (fit.c). */
#include "comm.h"

#include "e3g.h"

#include <stdlib.h>
#include <string.h>

#ifdef E3G_HAVE_MPI
#include <mpi.h>

static int started, rank_, size_ = 1;

/* Whether a launcher (mpirun / mpiexec / srun) started this process. A plain start stays out of
 * MPI altogether: Open MPI's singleton start would take over SIGTERM (and cost a daemon). */
static int launched(void)
{
    static const char *const vars[] = {"OMPI_COMM_WORLD_SIZE", "PMIX_RANK", "PMI_RANK",
                                       "PMI_SIZE"};
    for (size_t i = 0; i < sizeof vars / sizeof vars[0]; i++)
        if (getenv(vars[i]))
            return 1;
    return 0;
}

void e3g_comm_init(int *argc, char ***argv)
{
    if (!launched())
        return;
    int inited = 0;
    MPI_Initialized(&inited);
    if (!inited)
        MPI_Init(argc, argv);
    started = 1;
    MPI_Comm_rank(MPI_COMM_WORLD, &rank_);
    MPI_Comm_size(MPI_COMM_WORLD, &size_);
}

void e3g_comm_finalize(void)
{
    if (!started)
        return;
    MPI_Barrier(MPI_COMM_WORLD);
    MPI_Finalize();
    started = 0;
}

void e3g_comm_abort(int code)
{
    if (started && size_ > 1)
        MPI_Abort(MPI_COMM_WORLD, code);
    exit(code);
}

int e3g_comm_rank(void) { return started ? rank_ : 0; }
int e3g_comm_size(void) { return started ? size_ : 1; }
int e3g_comm_have_mpi(void) { return 1; }

void e3g_comm_barrier(void)
{
    if (started && size_ > 1)
        MPI_Barrier(MPI_COMM_WORLD);
}

static void gather(const void *in, const int *counts, void *out, MPI_Datatype t, size_t elem)
{
    if (!started || size_ == 1) {
        memmove(out, in, (size_t)counts[0] * elem);
        return;
    }
    int *displs = e3g_malloc((size_t)size_ * sizeof *displs);
    int off = 0;
    for (int r = 0; r < size_; r++)
        displs[r] = off, off += counts[r];
    MPI_Allgatherv(in, counts[rank_], t, out, counts, displs, t, MPI_COMM_WORLD);
    free(displs);
}

void e3g_comm_allgather_f64(const double *in, const int *counts, double *out)
{
    gather(in, counts, out, MPI_DOUBLE, sizeof *in);
}

void e3g_comm_allgather_f32(const float *in, const int *counts, float *out)
{
    gather(in, counts, out, MPI_FLOAT, sizeof *in);
}

void e3g_comm_bcast(void *buf, size_t bytes, int root)
{
    if (started && size_ > 1)
        MPI_Bcast(buf, (int)bytes, MPI_BYTE, root, MPI_COMM_WORLD);
}

#else /* one process */

void e3g_comm_init(int *argc, char ***argv) { (void)argc, (void)argv; }
void e3g_comm_finalize(void) {}
void e3g_comm_abort(int code) { exit(code); }
int e3g_comm_rank(void) { return 0; }
int e3g_comm_size(void) { return 1; }
int e3g_comm_have_mpi(void) { return 0; }
void e3g_comm_barrier(void) {}

void e3g_comm_allgather_f64(const double *in, const int *counts, double *out)
{
    memmove(out, in, (size_t)counts[0] * sizeof *in);
}

void e3g_comm_allgather_f32(const float *in, const int *counts, float *out)
{
    memmove(out, in, (size_t)counts[0] * sizeof *in);
}

void e3g_comm_bcast(void *buf, size_t bytes, int root) { (void)buf, (void)bytes, (void)root; }

#endif
