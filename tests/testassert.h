/* testassert.h — cmocka assertions shared by several unit tests (include after <cmocka.h>):
 * a relative-tolerance comparison and a check that an error message names what it should. */
#ifndef E3G_TESTASSERT_H
#define E3G_TESTASSERT_H

#include "e3g.h"

#include <math.h>
#include <string.h>

/* Fails unless |a - b| <= rel * max(|b|, 1e-30). */
static inline void t_assert_close_rel(double a, double b, double rel)
{
    if (!(fabs(a - b) <= rel * fmax(fabs(b), 1e-30)))
        fail_msg("%.9g vs %.9g (relative tolerance %g)", a, b, rel);
}

/* Fails unless err->msg contains a and (when b is not NULL) b. */
static inline void t_assert_msg(const e3g_err *err, const char *a, const char *b)
{
    if (!strstr(err->msg, a) || (b && !strstr(err->msg, b)))
        fail_msg("error message '%s' lacks '%s'%s%s", err->msg, a, b ? " / " : "", b ? b : "");
}

#endif
