/* Guest side of QEMU's `-device isa-debug-exit,iobase=0xf4,iosize=0x04`: write the
 * status to port 0xf4 and QEMU exits with (status << 1) | 1. So a guest status s
 * becomes host exit code 2s+1 (0 -> 1, 1 -> 3, ...); run-can-vm.sh undoes that.
 * Usage (as the guest's init, root): vm_exit STATUS   (0..127) */
#include <stdio.h>
#include <stdlib.h>
#include <sys/io.h>

int main(int argc, char **argv)
{
    int status = argc > 1 ? atoi(argv[1]) : 0;
    if (status < 0 || status > 127)
        status = 127;
    if (ioperm(0xf4, 4, 1) != 0) {
        perror("vm_exit: ioperm(0xf4)");
        return 1;
    }
    fflush(stdout);
    outl((unsigned)status, 0xf4);
    /* Not reached under QEMU with isa-debug-exit. */
    fprintf(stderr, "vm_exit: no isa-debug-exit device at 0xf4\n");
    return 1;
}
