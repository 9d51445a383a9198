/* embed.c — build-time tool: turns a text file into a C source defining
 * `const char NAME[]` with its contents (NUL-terminated). Usage: e3g-embed NAME IN OUT */
#include <stdio.h>

int main(int argc, char **argv)
{
    if (argc != 4) {
        fprintf(stderr, "usage: e3g-embed NAME IN OUT\n");
        return 2;
    }
    FILE *in = fopen(argv[2], "rb");
    if (!in) {
        perror(argv[2]);
        return 1;
    }
    FILE *out = fopen(argv[3], "wb");
    if (!out) {
        perror(argv[3]);
        fclose(in);
        return 1;
    }
    fprintf(out, "/* generated from %s by e3g-embed */\nconst char %s[] = {", argv[2], argv[1]);
    int c;
    long n = 0;
    while ((c = fgetc(in)) != EOF)
        fprintf(out, "%s%d,", (n++ % 24) ? "" : "\n", c);
    fprintf(out, "0};\n");
    fclose(in);
    return fclose(out) == 0 ? 0 : 1;
}
